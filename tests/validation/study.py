#!/usr/bin/python3
"""Accuracy against cost: the resolution study, the model ablation and the stability table.

One command reruns everything (runs already done with the same command line are reused from the
work folder; after editing a case file, delete the work folder):
    /usr/bin/python3 tests/validation/study.py [--build build] [--work /tmp/sph-study]
Writes, in tests/validation/results/:
    accuracy_vs_cost.json   one record per run: case, spacing, H/dx, model switches,
                            core-seconds, core-us per particle-step, every error metric
    accuracy_vs_cost.png    error against cost, log axes, Pareto front marked
    ablation.md             what each model term buys and what it costs
    stability.md            where methods fail, measured
    cheapest.md             each shipped case's accuracy_target and the cheapest run meeting it
    wall_profile.md         the dam breaks' right-wall pressure profile: the plateau at every wall
                            sensor (0.01H .. 0.4H), its vertical gradient, the run-up, the first impact
--cases CASE[:H_dx:H_dx...][,...] runs the whole study (resolution, ablation, stability) for the named cases only
(and only those levels where given) and keeps the other cases' records in accuracy_vs_cost.json.
--update CASE:H_dx[,...] reruns just those resolution runs and replaces their records in
accuracy_vs_cost.json, then redraws the chart and rewrites ablation.md, cheapest.md and wall_profile.md
from the records (stability.md is kept). CASE:H_dx=RUN_DIR takes the record from a finished run of that
case at that spacing instead (its own summary.json gives its ranks, threads and cost), for example the
runs of tests/bench/flume_study.sh.
Each run is one rank, one thread; --jobs N runs N of them side by side (default 1). Keep the
machine otherwise quiet, and quote costs from runs made with the same --jobs.
The metrics are defined in metrics.py (and in the README).
"""
import argparse
import concurrent.futures
import json
import math
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import metrics  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
RESULTS = os.path.join(HERE, "results")
CASES = os.path.join(ROOT, "engine", "cases")

BASE_2D_DAM = ["physics.alpha=0.01"]

# Per case: its column height H, the run length, the gauge interval, the resolutions (H/dx) of
# the resolution study, and the resolution of the ablation. Every level fills the fluid blocks
# with a whole number of particles (M&M's column is H/2 wide: H/dx even).
STUDY = {
    "martin_moyce_2d": {"H": 0.1143, "sets": ["time.end=0.2", "output.gauge_interval=0.001"],
                        "levels": [24, 50, 100, 200], "ablation_level": 50},
    # t sqrt(g/H) = 6: past the first impact and the plateau window [3, 5]. The study's base model
    # keeps alpha = 0.01, the one it was run from; its ablation chose the case's alpha = 0.02.
    "dam_break_2d": {"H": 1.0, "sets": ["time.end=1.92", "output.gauge_interval=0.001"] + BASE_2D_DAM,
                     "levels": [25, 50, 71, 100], "ablation_level": 50},
    # 5 s: settling and the first seconds of rest (the 20 s run is in the stability table)
    "still_water_2d": {"H": 0.5, "sets": ["time.end=5", "output.gauge_interval=0.01"],
                       "levels": [10, 25, 50], "ablation_level": None},
    # the 3D dam break (1 m wide): coarse resolutions only, to check its own target (H/dx = 25
    # takes about 45 min on one core here)
    "dam_break_3d": {"H": 1.0, "sets": ["time.end=1.92", "output.gauge_interval=0.002"],
                     "levels": [10, 20], "ablation_level": None},
    # the falling wedge (issue 14): "H" is the wedge's breadth, 0.5 m, so levels 50, 100 and 200 are
    # dx = 0.01, 0.005 and 0.0025 m (45,000 to 720,000 fluid particles); 30 ms after keel contact
    "wedge_entry_2d": {"H": 0.5, "sets": ["time.end=0.03"], "levels": [50, 100, 200], "ablation_level": None},
    # the Stokes flume (issue 13): "H" is the depth, 0.7 m, so levels 14, 20 and 28 are dx = 0.05, 0.035 and
    # 0.025 m; the whole 24 s, judged over periods 5-10 after the ramp
    "stokes_flume_2d": {"H": 0.7, "sets": [], "levels": [14, 20, 28], "ablation_level": None},
}

# Model ablation: each term switched off or varied, one at a time, against the shipped model.
ABLATION = [
    ("full model", {}),
    ("no delta-SPH", {"physics.delta_sph": 0}),
    ("no shifting", {"physics.shifting": False}),
    ("alpha 0.005", {"physics.alpha": 0.005}),
    ("alpha 0.02", {"physics.alpha": 0.02}),
    ("alpha 0.05", {"physics.alpha": 0.05}),
    ("no-slip walls", {"physics.wall": "no_slip"}),
    ("cubic spline", {"physics.kernel": "cubic_spline"}),
    ("h/dx 1.2", {"physics.smoothing_ratio": 1.2}),
    ("h/dx 2.0", {"physics.smoothing_ratio": 2.0}),
]


def engine(args):
    return os.path.join(args.build, "bin", "sph-engine")


def run_case(args, case, label, sets, study, switches=None, level=None, order=False, np=1):
    """Runs (or reuses) one engine run and returns its record."""
    out = os.path.join(args.work, f"{case}__{label}".replace(" ", "_").replace("/", "_"))
    sets = ["output.snapshot_interval=0"] + sets
    cmd = [engine(args), "run", os.path.join(CASES, case + ".json"), "--out", out, "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    if np > 1:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(np)] + cmd
    stamp = os.path.join(out, "study_args.json")
    if not (os.path.exists(stamp) and json.load(open(stamp)) == cmd and os.path.exists(os.path.join(out, "summary.json"))):
        t0 = time.time()
        rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True).returncode
        print(f"  {case:16s} {label:24s} exit {rc}, {time.time() - t0:6.1f} s", flush=True)
        json.dump(cmd, open(stamp, "w"))
    return record_of(out, case, label, study, switches, level, order)


def record_of(out, case, label, study, switches=None, level=None, order=False):
    """The record of a finished run folder: its cost and model from its own summary.json, its metrics."""
    summary = json.load(open(os.path.join(out, "summary.json")))
    case_doc = summary["resolved_case"]
    rec = {
        "case": case, "label": label, "study": study, "status": summary["status"],
        "spacing": case_doc["particle_spacing"], "H_over_dx": level,
        "switches": switches or {},
        "model": case_doc["physics"],
        "ranks": summary["ranks"], "steps": summary["steps"], "n_fluid": summary["n_fluid"],
        # cores = ranks x threads (a run with OMP_NUM_THREADS > 1 counts every thread's core)
        "core_seconds": summary["step_loop_time_s"] * summary["ranks"] * summary.get("threads_per_rank", 1),
        "threads_per_rank": summary.get("threads_per_rank", 1),
        "core_us_per_particle_step": summary["core_us_per_particle_step"],
        # the ranks' thread CPU time in the SPH passes: the cost where the machine was shared
        "sph_cpu_seconds": sum(r.get("sph_cpu", 0.0) for r in summary.get("per_rank", [])),
        "wall_reflections": summary.get("wall_reflections", 0), "lost_particles": summary.get("lost_particles", 0),
        "contact_pushes": summary.get("contact_pushes", 0),
        "dir": out,
    }
    # an unstable run keeps the metrics of the part it ran (its final snapshot is not written)
    rec["metrics"] = metrics.run_metrics(out, order=order)
    rec["metrics"]["crossings"] = metrics.crossings(out)
    return rec


def chosen(args, case, lv=None):
    """Whether --cases (all cases when absent) names this case, and this level of it."""
    if args.cases is None:
        return True
    if case not in args.cases:
        return False
    return lv is None or args.cases[case] is None or lv in args.cases[case]


def resolution_runs(args):
    """Futures of the resolution runs' records (run on args.pool)."""
    recs = []
    for case, st in STUDY.items():
        for lv in st["levels"]:
            if not chosen(args, case, lv):
                continue
            dx = st["H"] / lv
            recs.append(args.pool.submit(run_case, args, case, f"H_dx_{lv:g}",
                                         st["sets"] + [f"particle_spacing={dx:.9g}"], "resolution", level=lv))
    return recs


def ablation_runs(args):
    recs = []
    for case, st in STUDY.items():
        lv = st["ablation_level"]
        if lv is None or not chosen(args, case):
            continue
        dx = st["H"] / lv
        for label, sw in ABLATION:
            sets = st["sets"] + [f"particle_spacing={dx:.9g}"] + [f"{k}={json.dumps(v)}" for k, v in sw.items()]
            recs.append(args.pool.submit(run_case, args, case, f"ablation_{label}", sets, "ablation", switches=sw,
                                         level=lv, order=True))
    return recs


# --- the chart ---------------------------------------------------------------------------------

CHART = [("martin_moyce_2d", "front_rms_H", "front RMS / H"),
         ("dam_break_2d", "front_rms_H", "front RMS / H"),
         ("dam_break_2d", "plateau_err", "|plateau - Buchner| / (rho g H)"),
         ("dam_break_2d", "noise", "noise / (rho g H)"),
         ("dam_break_2d", "impact_time_err", "|impact time - Buchner| (t sqrt(g/H))"),
         ("dam_break_2d", "p_rms_marrone", "RMS vs Marrone / (rho g H)"),
         ("dam_break_2d", "plateau_0267H_err_marrone", "|plateau 0.267H - Marrone| / (rho g H)"),
         ("still_water_2d", "hydrostatic_err", "|p_bottom / (rho g h) - 1|"),
         ("wedge_entry_2d", "wedge_peak_err", "wedge: |peak force / Zhao's - 1|"),
         ("wedge_entry_2d", "wedge_v20_err", "wedge: |v(20 ms) - Zhao's| (m/s)"),
         ("stokes_flume_2d", "wave_a1_err", "flume: |a1 / (H/2) - 1|, worst of 1, 2, 3 L"),
         ("stokes_flume_2d", "wave_a2_err", "flume: |a2 / Stokes-2 - 1|, worst of 1, 2, 3 L")]


def pareto(points):
    """Indices of the points no other point beats in both cost and error (both minimised)."""
    idx = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in idx:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def chart(records, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 6, figsize=(27, 8.5))
    for ax, (case, key, name) in zip(axes.flat, CHART):
        pts, labels, kinds = [], [], []
        for r in records:
            if r["case"] != case or key not in r["metrics"]:
                continue
            pts.append((r["core_seconds"], max(abs(r["metrics"][key]), 1e-4)))
            labels.append(f"H/dx {r['H_over_dx']}" if r["study"] == "resolution" else r["label"].replace("ablation_", ""))
            kinds.append("unstable" if r["status"] != "completed" else r["study"])
        if not pts:
            continue
        for kind, marker, colour in (("resolution", "o", "tab:blue"), ("ablation", "s", "tab:orange"),
                                     ("unstable", "x", "tab:red")):
            xs = [p[0] for p, k in zip(pts, kinds) if k == kind]
            ys = [p[1] for p, k in zip(pts, kinds) if k == kind]
            if xs:
                ax.scatter(xs, ys, marker=marker, color=colour, zorder=3,
                           label="unstable (up to where it stopped)" if kind == "unstable" else kind)
        front = [i for i in pareto([p if k != "unstable" else (math.inf, math.inf) for p, k in zip(pts, kinds)])
                 if kinds[i] != "unstable"]
        ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "k--", lw=1, label="Pareto front", zorder=2)
        for (x, y), lab in zip(pts, labels):
            ax.annotate(lab, (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("cost (core-seconds)")
        ax.set_ylabel(name)
        ax.set_title(f"{case}: {key}", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(CHART):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("Accuracy against cost (one rank; cores = threads; errors against Martin & Moyce, Buchner, Marrone, Zhao et al., Stokes-2)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# --- tables ------------------------------------------------------------------------------------

def fmt(v, digits=3):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def ablation_table(records):
    lines = ["# Model ablation", "",
             "Each term switched off or varied alone, at H/dx = 50, one rank. Cost: core-µs per particle-step and "
             "its change against the full model (a term's share of step time is minus that change when it is "
             "switched off). Errors as defined in metrics.py.", ""]
    for case in STUDY:
        rows = [r for r in records if r["case"] == case and r["study"] == "ablation"]
        if not rows:
            continue
        full = next((r for r in rows if r["label"] == "ablation_full model"), None)
        keys = ["front_rms_H", "front_lead_H"] + (["plateau_err", "plateau_001H", "plateau_0267H", "profile_gradient", "noise", "hf_energy", "impact_peak_err",
                                                   "impact_time_err", "p_rms_marrone", "p_rms_marrone_low",
                                                   "p_min", "p_max"]
                                                  if case == "dam_break_2d" else []) + ["min_pair_dx", "fragments", "stray_particles"]
        lines += [f"## {case}", "", "| variant | status | core-µs/p-step | cost vs full | " + " | ".join(keys) + " |",
                  "|---" * (4 + len(keys)) + "|"]
        for r in rows:
            share = (r["core_us_per_particle_step"] / full["core_us_per_particle_step"] - 1) if full else None
            lines.append(f"| {r['label'].replace('ablation_', '')} | {r['status']} | {fmt(r['core_us_per_particle_step'])} | "
                         f"{'' if share is None else f'{100 * share:+.1f} %'} | "
                         + " | ".join(fmt(r["metrics"].get(k)) for k in keys) + " |")
        lines.append("")
    return "\n".join(lines)


def dt_bound(args):
    """The engine's stability bound on a fixed dt, read from its refusal of a far too large dt."""
    out = os.path.join(args.work, "dt_probe")
    p = subprocess.run([engine(args), "run", os.path.join(CASES, "dam_break_2d.json"), "--out", out, "--quiet",
                        "--set", "particle_spacing=0.04", "--set", "time.dt=1"], capture_output=True, text=True)
    msg = p.stderr
    import re
    m = re.search(r"exceeds the stability bound ([0-9.eE+-]+) s", msg)
    return p.returncode, msg.strip(), float(m.group(1)) if m else None


def no_nan_in_outputs(run):
    import glob
    import h5py
    import numpy as np
    if not metrics.finite_gauges(run):
        return False
    for f in glob.glob(os.path.join(run, "particles_*.h5")):
        with h5py.File(f, "r") as h:
            for k in h:
                if not np.all(np.isfinite(np.array(h[k]))):
                    return False
    return True


def stability(args, records):
    rows = []
    abl = {r["label"].replace("ablation_", ""): r for r in records if r["case"] == "dam_break_2d" and r["study"] == "ablation"}
    full, nod, nos = abl.get("full model"), abl.get("no delta-SPH"), abl.get("no shifting")
    if full and nod and "hf_energy" in full["metrics"]:
        if nod["metrics"].get("hf_energy") is not None:
            ratio = nod["metrics"]["hf_energy"] / full["metrics"]["hf_energy"]
            rows.append(("without delta-SPH: wall-pressure noise", f"high-frequency energy {ratio:.1f}x the delta-SPH run's; "
                         f"noise {fmt(nod['metrics'].get('noise'))} vs {fmt(full['metrics'].get('noise'))} rho g H; "
                         f"extremes {fmt(nod['metrics'].get('p_min'))} .. {fmt(nod['metrics'].get('p_max'))} vs "
                         f"{fmt(full['metrics'].get('p_min'))} .. {fmt(full['metrics'].get('p_max'))}"))
        else:
            rows.append(("without delta-SPH: wall-pressure noise", f"run {nod['status']}"))
    if full and nos:
        rows.append(("without shifting: clumping and voids",
                     f"min pair distance {fmt(nos['metrics'].get('min_pair_dx'))} dx vs {fmt(full['metrics'].get('min_pair_dx'))} dx; "
                     f"fragments {nos['metrics'].get('fragments')} vs {full['metrics'].get('fragments')}; stray particles "
                     f"{nos['metrics'].get('stray_particles')} vs {full['metrics'].get('stray_particles')}"))
    rc, msg, bound = dt_bound(args)
    rows.append(("fixed dt above the CFL bound", f"exit {rc} before the first step: \"{msg.splitlines()[-1] if msg else ''}\""))
    if bound:
        for frac in (0.99, 1.0):
            r = run_case(args, "dam_break_2d", f"dt_edge_{frac}", BASE_2D_DAM + ["particle_spacing=0.04", "time.end=1.92",
                         f"time.dt={bound * frac:.9g}", "output.snapshot_interval=0.5"], "stability")
            s = json.load(open(os.path.join(r["dir"], "summary.json")))
            rows.append((f"fixed dt = {frac} x bound ({bound * frac:.3g} s), H/dx = 25, to t sqrt(g/H) = 6",
                         f"{s['status']}{': ' + s['error'] if 'error' in s else ''}; outputs finite: {no_nan_in_outputs(r['dir'])}; "
                         f"wall pressure {fmt(r['metrics'].get('p_min'))} .. {fmt(r['metrics'].get('p_max'))} rho g H"))
    # long still water
    r = run_case(args, "still_water_2d", "long_20s", ["particle_spacing=0.05", "time.end=20", "output.gauge_interval=0.05"],
                 "stability")
    summary, g = metrics.read_run(r["dir"])
    import numpy as np
    h0 = 0.5
    late = g["t"] >= 18
    p_ref = 1000 * 9.81 * h0
    rows.append((f"still water, 20 s (H/dx = {h0 / summary['resolved_case']['particle_spacing']:g})",
                 f"{summary['status']}; surface {float(np.mean(g['surface'][late])):.4f} m (initial {h0}); "
                 f"bottom pressure {float(np.mean(g['p_bottom'][late])) / p_ref:.4f} rho g h; "
                 f"kinetic energy at the end {float(g['kinetic_energy'][-1]):.3g} J/m; "
                 f"wall reflections {summary.get('wall_reflections')}, lost {summary.get('lost_particles')}"))
    # violent impact: the resolution runs
    for rr in records:
        if rr["case"].startswith("dam_break") and rr["study"] == "resolution" and "p_max" in rr["metrics"]:
            rows.append((f"violent impact{', 3D' if rr['case'] == 'dam_break_3d' else ''}, H/dx = {rr['H_over_dx']}",
                         f"wall pressure {fmt(rr['metrics']['p_min'])} .. {fmt(rr['metrics']['p_max'])} rho g H; "
                         f"wall reflections {rr['wall_reflections']}, contact-layer pushes {rr.get('contact_pushes', '–')}"))
    lines = ["# Stability where methods fail", "", "| scene | measured |", "|---|---|"]
    lines += [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(lines) + "\n"


def cheapest(records):
    lines = ["# The cheapest run that meets each case's accuracy_target", ""]
    for case in STUDY:
        doc = json.load(open(os.path.join(CASES, case + ".json")))
        target = {k: v for k, v in doc.get("accuracy_target", {}).items() if k != "basis"}
        if not target:
            continue
        lines += [f"## {case}", "", f"target: {json.dumps(target)}", "",
                  "| run | core-seconds | meets | " + " | ".join(target) + " |", "|---" * (3 + len(target)) + "|"]
        ok = []
        for r in sorted((r for r in records if r["case"] == case and r["study"] in ("resolution", "ablation")),
                        key=lambda r: r["core_seconds"]):
            vals = [r["metrics"].get(k if k != "min_pair_dx_below" else "min_pair_dx") for k in target]
            meets = r["status"] == "completed" and all(
                v is not None and (abs(v) <= b if k != "min_pair_dx_below" else 1 - v <= b)
                for (k, b), v in zip(target.items(), vals))
            if meets:
                ok.append(r)
            lines.append(f"| {r['label']} | {r['core_seconds']:.1f} | {'yes' if meets else 'no'} | " + " | ".join(fmt(v) for v in vals) + " |")
        lines += ["", f"cheapest meeting the target: **{ok[0]['label']}** ({ok[0]['core_seconds']:.1f} core-s)" if ok
                  else "no run meets the target", ""]
    return "\n".join(lines)


PROFILE_KEYS = ["plateau_001H", "plateau_01H", "plateau_019H", "plateau_0267H", "plateau_04H", "profile_gradient",
                "plateau_0267H_err_marrone", "impact_time", "impact_peak", "impact_peak_001H", "runup_max", "runup_max_time"]


def profile_table(records):
    """The right-wall pressure profile of every dam-break run that has the wall sensors."""
    lines = ["# The dam break's right-wall pressure profile", "",
             "Plateau: the mean of p/(rho g H) over t sqrt(g/H) in [3, 5] at each wall sensor; gradient: minus the "
             "least-squares slope over 0.01H..0.267H, in rho g (hydrostatic 1); Marrone's P1 as the reference file "
             "places it (0.267H); impact time and peak of the 0.19H sensor, peak of the 0.01H sensor (running mean "
             "0.1); run-up: the highest free surface along the wall over [2, 6] (z/H) and when. Definitions: "
             "metrics.py.", "",
             "| case | run | H/dx | " + " | ".join(PROFILE_KEYS) + " |", "|---" * (3 + len(PROFILE_KEYS)) + "|"]
    for r in records:
        if not r["case"].startswith("dam_break") or "plateau_001H" not in r["metrics"]:
            continue
        lines.append(f"| {r['case']} | {r['label']} | {r['H_over_dx']} | " +
                     " | ".join(fmt(r["metrics"].get(k)) for k in PROFILE_KEYS) + " |")
    return "\n".join(lines) + "\n"


def update(args, spec):
    """Reruns the named resolution runs and updates their records in accuracy_vs_cost.json: the
    metrics are the new run's, the cost stays the recorded one where a record exists (the rerun may
    share the machine, the study's costs were measured on a quiet one); a metric both runs have that
    differs is printed (the dynamics should be bitwise the same)."""
    path = os.path.join(RESULTS, "accuracy_vs_cost.json")
    doc = json.load(open(path))
    for item in spec.split(","):
        item, _, given = item.partition("=")
        case, lv = item.split(":")
        lv = int(lv)
        st = STUDY[case]
        if given:  # a run made elsewhere with the same case and spacing (e.g. tests/bench/flume_study.sh)
            doc_case = json.load(open(os.path.join(given, "summary.json")))["resolved_case"]
            if abs(doc_case["particle_spacing"] - st["H"] / lv) > 1e-12 or doc_case.get("name") != case:
                raise SystemExit(f"{given} is not {case} at H/dx {lv}")
            rec = record_of(given, case, f"H_dx_{lv:g}", "resolution", level=lv)
        else:
            rec = run_case(args, case, f"H_dx_{lv:g}", st["sets"] + [f"particle_spacing={st['H'] / lv:.9g}"], "resolution",
                           level=lv)
        rec = {k: v for k, v in rec.items() if k != "dir"}
        same = [i for i, r in enumerate(doc["runs"]) if r["case"] == case and r["study"] == "resolution" and r["H_over_dx"] == lv]
        if same:
            old = doc["runs"][same[0]]
            for k, v in old["metrics"].items():
                if k in rec["metrics"] and rec["metrics"][k] != v:
                    print(f"  {case} H/dx {lv}: {k} was {v}, now {rec['metrics'][k]}")
            old["metrics"] = rec["metrics"]
        else:
            doc["runs"].append(rec)
    json.dump(doc, open(path, "w"), indent=1)
    chart(doc["runs"], os.path.join(RESULTS, "accuracy_vs_cost.png"))
    open(os.path.join(RESULTS, "ablation.md"), "w").write(ablation_table(doc["runs"]))
    open(os.path.join(RESULTS, "cheapest.md"), "w").write(cheapest(doc["runs"]))
    open(os.path.join(RESULTS, "wall_profile.md"), "w").write(profile_table(doc["runs"]))
    print(f"updated {path} and wall_profile.md")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--work", default="/tmp/sph-study")
    ap.add_argument("--jobs", type=int, default=1, help="runs side by side (each one rank)")
    ap.add_argument("--only", choices=["resolution", "ablation"],
                    help="run just these runs into the work folder and write no results (to split the work)")
    ap.add_argument("--cases", metavar="CASE[:H_dx:H_dx...][,...]",
                    help="the full study for these cases only (and only these levels where given); the records of "
                         "the others are kept from accuracy_vs_cost.json")
    ap.add_argument("--update", metavar="CASE:H_dx[=RUN_DIR][,...]",
                    help="rerun these resolution runs (or take them from RUN_DIR) and replace their records")
    args = ap.parse_args()
    if args.cases is not None:
        spec, args.cases = args.cases, {}
        for item in spec.split(","):
            case, *lvs = item.split(":")
            if case not in STUDY:
                raise SystemExit(f"--cases: {case} is not a case of the study ({', '.join(STUDY)})")
            args.cases[case] = [int(v) for v in lvs] or None
    args.pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs))
    os.makedirs(args.work, exist_ok=True)
    os.makedirs(RESULTS, exist_ok=True)
    if args.update:
        update(args, args.update)
        return
    if args.only:
        runs = resolution_runs(args) if args.only == "resolution" else ablation_runs(args)
        for f in runs:
            f.result()
        return
    records = [f.result() for f in resolution_runs(args) + ablation_runs(args)]
    path = os.path.join(RESULTS, "accuracy_vs_cost.json")
    if args.cases is not None:  # keep the records this run did not redo; resolution first, by case and level
        redone = {(r["case"], r["study"], r["H_over_dx"] if r["study"] == "resolution" else r["label"]) for r in records}
        kept = [r for r in json.load(open(path))["runs"]
                if (r["case"], r["study"], r["H_over_dx"] if r["study"] == "resolution" else r["label"]) not in redone]
        order = {case: i for i, case in enumerate(STUDY)}
        records = sorted(kept + records, key=lambda r: (r["study"] != "resolution", order.get(r["case"], len(order)),
                                                        r["H_over_dx"] or 0))
    out = [{k: v for k, v in r.items() if k != "dir"} for r in records]
    json.dump({"generated_by": "tests/validation/study.py", "runs": out}, open(path, "w"), indent=1)
    chart(records, os.path.join(RESULTS, "accuracy_vs_cost.png"))
    open(os.path.join(RESULTS, "ablation.md"), "w").write(ablation_table(records))
    open(os.path.join(RESULTS, "cheapest.md"), "w").write(cheapest(records))
    open(os.path.join(RESULTS, "stability.md"), "w").write(stability(args, records))
    open(os.path.join(RESULTS, "wall_profile.md"), "w").write(profile_table(out))
    print(f"wrote {RESULTS}/accuracy_vs_cost.json ({len(out)} runs), its chart and tables")


if __name__ == "__main__":
    main()
