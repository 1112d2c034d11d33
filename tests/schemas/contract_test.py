#!/usr/bin/python3
"""Contract tests: what the programs read and write is what schemas/ says (JSON Schema 2020-12,
Debian's python3-jsonschema).

  contract_test.py cases                                   every engine/cases/*.json
  contract_test.py engine ENGINE MPIRUN                    a short 2-rank run: case.resolved.json,
                                                           every telemetry.ndjson line
  contract_test.py api SERVICE ENGINE MPIRUN               sph-service on 127.0.0.1 with ENGINE
                                                           (tests/service/fake_engine.sh or the
                                                           real one): each main endpoint's answer
                                                           against schemas/openapi.json

Every answer must have a status and content type that openapi.json lists for its path and
method, and, where it lists a schema, validate against it. Exit 0 only when everything checked
validates and every check ran.
"""
import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

import jsonschema
from jsonschema import Draft202012Validator

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCHEMAS = ROOT / "schemas"
failures = []


def load(name):
    return json.loads((SCHEMAS / name).read_text())


def validator(schema, root=None):
    Draft202012Validator.check_schema(schema)
    resolver = jsonschema.RefResolver.from_schema(root if root is not None else schema)
    return Draft202012Validator(schema, resolver=resolver)


def undocumented(v, instance):
    """Keys of `instance` that no applicable schema names in its `properties`, at every object
    that some applicable schema describes with `properties` while none says what other keys are
    (additionalProperties, patternProperties, unevaluatedProperties): a field the program writes
    and the schema forgot is drift, even where extra keys are allowed. Applicable: through $ref,
    allOf, the anyOf/oneOf branches and if/then/else that the instance takes."""
    seen = {}  # location -> [named keys, described, open]

    def valid(sub, inst):
        return not any(True for _ in v.evolve(schema=sub).iter_errors(inst))

    def walk(schema, inst, at):
        if not isinstance(schema, dict):
            return
        if "$ref" in schema:
            with v.resolver.resolving(schema["$ref"]) as target:
                walk(target, inst, at)
        for sub in schema.get("allOf", []):
            walk(sub, inst, at)
        for key in ("anyOf", "oneOf"):
            for sub in schema.get(key, []):
                if valid(sub, inst):
                    walk(sub, inst, at)
        if "if" in schema:
            branch = schema.get("then") if valid(schema["if"], inst) else schema.get("else")
            walk(branch, inst, at)
        if isinstance(inst, dict):
            entry = seen.setdefault(at, [set(), False, False])
            props = schema.get("properties", {})
            entry[0] |= set(props)
            entry[1] |= "properties" in schema
            # `additionalProperties: true` allows keys a reader skips; the writer's own keys
            # should still be described. A schema for the other keys closes the object.
            entry[2] |= any(k in schema and schema[k] is not True
                            for k in ("additionalProperties", "patternProperties",
                                      "unevaluatedProperties"))
            for k, sub in props.items():
                if k in inst:
                    walk(sub, inst[k], f"{at}/{k}")
            extra = schema.get("additionalProperties")
            if isinstance(extra, dict):
                for k in inst:
                    if k not in props:
                        walk(extra, inst[k], f"{at}/{k}")
        if isinstance(inst, list):
            items = schema.get("items")
            for i, item in enumerate(inst[:50]):
                if isinstance(items, dict):
                    walk(items, item, f"{at}/{i}")

    walk(v.schema, instance, "")
    found = [f"{at}/{k}" for at, (named, described, open_) in seen.items()
             if described and not open_ for k in instance_at(instance, at) if k not in named]
    return sorted(set(re.sub(r"/[0-9]+(?=/|$)", "/*", f) for f in found))


def instance_at(instance, at):
    for part in [p for p in at.split("/") if p]:
        instance = instance[int(part)] if isinstance(instance, list) else instance[part]
    return instance


def check(what, v, instance):
    errors = sorted(v.iter_errors(instance), key=lambda e: list(e.absolute_path))
    for e in errors[:5]:
        path = "/" + "/".join(str(p) for p in e.absolute_path)
        failures.append(f"{what}: at {path}: {e.message[:300]}")
    if not errors:
        for key in undocumented(v, instance):
            failures.append(f"{what}: {key} is written but not in the schema")
    return not errors and not failures_for(what)


def failures_for(what):
    return [f for f in failures if f.startswith(what + ":")]


def run_cases():
    v = validator(load("case.schema.json"))
    files = sorted((ROOT / "engine" / "cases").glob("*.json"))
    assert files, "no shipped cases"
    for f in files:
        check(f"engine/cases/{f.name}", v, json.loads(f.read_text()))
    print(f"{len(files)} shipped cases checked against case.schema.json")


def run_engine(engine, mpirun):
    case_v = validator(load("case.schema.json"))
    tele_v = validator(load("telemetry.schema.json"))
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "out"
        cmd = mpirun + ["-np", "2", engine, "run", str(ROOT / "engine/cases/dam_break_2d.json"),
                        "--out", str(out), "--quiet", "--set", "particle_spacing=0.05",
                        "--set", "time.end=0.02", "--set", "telemetry.interval=1",
                        "--set", "decomposition.grid=[2,1]"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            failures.append(f"engine run failed ({r.returncode}): {r.stderr[-2000:]}")
            return
        resolved = json.loads((out / "case.resolved.json").read_text())
        check("case.resolved.json", case_v, resolved)
        lines = (out / "telemetry.ndjson").read_text().splitlines()
        if len(lines) < 2:
            failures.append(f"telemetry.ndjson has {len(lines)} lines")
        for i, line in enumerate(lines):
            rec = json.loads(line)
            check(f"telemetry.ndjson line {i + 1}", tele_v, rec)
            if sorted(r["rank"] for r in rec["ranks"]) != [0, 1]:
                failures.append(f"telemetry.ndjson line {i + 1}: ranks are not 0 and 1 once each")
        print(f"case.resolved.json and {len(lines)} telemetry lines checked")


class Api:
    """The openapi.json side: the documented responses of (method, path template)."""

    def __init__(self):
        self.doc = load("openapi.json")
        Draft202012Validator.check_schema({"$defs": self.doc["components"]["schemas"]})
        self.checked = []

    def deref(self, obj):
        while isinstance(obj, dict) and "$ref" in obj and obj["$ref"].startswith("#/components/responses/"):
            obj = self.doc["components"]["responses"][obj["$ref"].split("/")[-1]]
        return obj

    def validate(self, method, template, status, content_type, body):
        where = f"{method.upper()} {template} -> {status}"
        op = self.doc["paths"].get(template, {}).get(method)
        if op is None:
            failures.append(f"{where}: not in openapi.json")
            return
        responses = op.get("responses", {})
        response = responses.get(str(status)) or responses.get(f"{str(status)[0]}XX") or responses.get("default")
        if response is None:
            failures.append(f"{where}: status not documented (documented: {sorted(responses)})")
            return
        response = self.deref(response)
        content = response.get("content", {})
        media = (content_type or "").split(";")[0].strip()
        if not content:
            if body:
                failures.append(f"{where}: documented without content, answered {media} ({len(body)} bytes)")
            return
        if media not in content:
            failures.append(f"{where}: content type {media!r} not documented ({sorted(content)})")
            return
        schema = content[media].get("schema")
        if schema is None or not media.endswith("json"):
            return
        try:
            instance = json.loads(body)
        except json.JSONDecodeError as e:
            failures.append(f"{where}: not JSON: {e}")
            return
        # Validate in the context of the whole document, so #/components/... resolve.
        v = Draft202012Validator(schema, resolver=jsonschema.RefResolver("", self.doc))
        if check(where, v, instance):
            self.checked.append(where)


def request(base, method, path, token=None, body=None):
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(base + path, data=data, method=method.upper())
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.headers.get("Content-Type"), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type"), e.read()


def run_api(service, engine, mpirun_program):
    api = Api()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="sph-contract-"))
    data = tmp / "data"
    log = open(tmp / "service.log", "w+")
    proc = subprocess.Popen([service, "--listen", "127.0.0.1:0", "--data", str(data),
                             "--engine", engine, "--mpirun", mpirun_program,
                             "--max-ranks", "2", "--kill-grace", "1", "--poll-interval", "0.02"],
                            stdout=log, stderr=subprocess.STDOUT, cwd=tmp, start_new_session=True)
    try:
        port = None
        for _ in range(400):
            log.seek(0)
            m = re.search(r"listening on http://127\.0\.0\.1:([0-9]+)", log.read())
            if m:
                port = int(m.group(1))
                break
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        if port is None:
            log.seek(0)
            failures.append("sph-service did not start: " + log.read()[-2000:])
            return
        base = f"http://127.0.0.1:{port}"
        token = (data / "token").read_text().strip()

        def call(method, template, path, body=None, auth=True, expect=None):
            status, ctype, payload = request(base, method, path, token if auth else None, body)
            if expect is not None and status not in expect:
                failures.append(f"{method.upper()} {path}: status {status}, expected {expect}: {payload[:300]!r}")
            api.validate(method, template, status, ctype, payload)
            return status, payload

        call("get", "/api/v1/health", "/api/v1/health", auth=False, expect={200})
        case = json.loads((ROOT / "engine/cases/dam_break_2d.json").read_text())
        # The fake engine reads its behaviour from the description; the real one runs this small
        # case (about 1,000 particles, 40 steps on 2 ranks).
        case["description"] = "fake:steps=12,sleep=0.01"
        case["particle_spacing"] = 0.05
        case["time"]["end"] = 0.02
        case["output"]["snapshot_interval"] = 0.01
        status, payload = call("post", "/api/v1/cases", "/api/v1/cases",
                               {"name": "contract", "case": case, "ranks": 2}, expect={201})
        if status != 201:
            return
        cid = json.loads(payload)["id"]
        bad = dict(case, particle_spacing=-1)
        call("post", "/api/v1/cases", "/api/v1/cases", {"name": "bad", "case": bad, "ranks": 1}, expect={400, 422})
        call("post", "/api/v1/cases", "/api/v1/cases", {"name": "x", "case": case}, auth=False, expect={401})
        state = None
        for _ in range(600):
            status, _, payload = request(base, "get", f"/api/v1/cases/{cid}", token)
            state = json.loads(payload).get("state") if status == 200 else None
            if state not in ("queued", "running"):
                break
            time.sleep(0.05)
        if state != "completed":
            failures.append(f"the fake case ended {state!r}")
        c = f"/api/v1/cases/{cid}"
        t = "/api/v1/cases/{id}"
        call("get", "/api/v1/cases", "/api/v1/cases", expect={200})
        call("get", t, c, expect={200})
        call("get", t, "/api/v1/cases/987654", expect={404})
        for sub in ("heatmap", "steps", "summary", "gauges", "layout", "artifacts", "accuracy"):
            call("get", t + "/" + sub, c + "/" + sub)
        call("get", t + "/steps", c + "/steps?from=abc", expect={400})
        # The heat-map metrics are defined once (service/store.cpp): the service's refusal of an
        # unknown one lists them, and openapi.json's enum and the page's METRICS must say the same.
        status, payload = call("get", t + "/heatmap", c + "/heatmap?metric=bogus", expect={400})
        listed = re.findall(r"[a-z_]+", json.loads(payload).get("detail", "").split("expected", 1)[-1])
        listed = [m for m in listed if m != "or"]
        spec = json.loads((SCHEMAS / "openapi.json").read_text())
        enum = next(p["schema"]["enum"] for p in spec["paths"]["/api/v1/cases/{id}/heatmap"]["get"]["parameters"]
                    if p.get("name") == "metric")
        page = re.findall(r"\['([a-z_]+)', '", re.search(r"const METRICS = \[(.*?)\];",
                          (ROOT / "service/web/src/app.js").read_text(), re.S).group(1))
        if not (listed == enum == page) or len(listed) < 5:
            failures.append(f"heat-map metrics differ: service {listed}, openapi.json {enum}, app.js {page}")
        call("post", t + "/cancel", c + "/cancel", body={})
        status, _, payload = request(base, "get", c + "/artifacts", token)
        names = [a["name"] for a in json.loads(payload).get("items", [])] if status == 200 else []
        snaps = [n for n in names if n.endswith(".h5")]
        if snaps:
            call("get", t + "/snapshots/{name}", f"{c}/snapshots/{snaps[0]}?max_points=50")
        for name in ("summary.json", "gauges.csv", "telemetry.ndjson"):
            if name in names:
                call("get", t + "/artifacts/{name}", f"{c}/artifacts/{name}", expect={200})
        call("get", "/", "/", auth=False, expect={200})
        print(f"{len(api.checked)} API answers validated against openapi.json:")
        for w in api.checked:
            print("  " + w)
        if len(api.checked) < 12:
            failures.append(f"only {len(api.checked)} answers had a schema to check")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    mode = sys.argv[1]
    if mode == "cases":
        run_cases()
    elif mode == "engine":
        run_engine(sys.argv[2], sys.argv[3].split(";"))
    elif mode == "api":
        run_api(os.path.abspath(sys.argv[2]), os.path.abspath(sys.argv[3]), sys.argv[4])
    else:
        sys.exit(f"unknown mode {mode}")
    for f in failures:
        print("FAIL " + f)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
