#!/usr/bin/python3
"""CI-sized wave checks (ctest Validation.Waves.*, label validation): the analysis on synthetic signals, and
the Stokes flume at a coarse resolution, run with the engine and judged by tests/validation/waves.py against
the tolerances argued in the README from the full study (tests/bench/flume_study.sh).
    wave_checks.py ENGINE CHECK WORKDIR
CHECK: analysis | flume | focused
Environment: SPH_MPIEXEC (default mpirun) runs the flume on 2 ranks.
"""
import json
import os
import shutil
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import waves  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
FLUME = os.path.join(ROOT, "engine", "cases", "stokes_flume_2d.json")

# CI size: d/dx = 14 (the shipped default) and periods 5-6 after the ramp (t = 12-16 s) instead of 5-10.
FLUME_CI_SETS = ["particle_spacing=0.05", "time.end=16.2", "output.snapshot_interval=0", "output.gauge_interval=0.02"]
FLUME_CI_PERIODS = (4, 6)
# What the CI run must reach: issue 13's targets (the case's accuracy_target) for the first harmonic, the
# phase, the decay and the reflection; the second harmonic at a gauge within 30 %: the target's 20 % holds
# from d/dx 20 (the shipped default, -13 % worst) but not at this CI size, d/dx 14, where a1 has lost 2.4 %
# by 3 L and the free wave that the SPH's weaker second-order response leaves (0.6 mm) beats with the bound
# wave (README "Wave flume"). Measured at this size over periods 5-6 with the full second-order stroke
# (2026-12-24 evening): 0.0080, 0.227, 0.0053 T, 0.0, 0.033 (0.278 for a2 with Madsen's stroke). Before the
# kernel change (h/dx 1.5, alpha 0.01) the same run gave 0.108, 0.404, 0.0459 T, 0.0209, 0.0279.
FLUME_CI = {"wave_a1_err": 0.05, "wave_a2_err": 0.3, "wave_phase_T": 0.05, "wave_decay_per_L": 0.05,
            "wave_reflection": 0.05}


def check(cond, what):
    print(("ok:   " if cond else "FAIL: ") + what)
    return cond


def run_engine(engine, case, out, sets, ranks=2):
    if os.path.isdir(out):
        shutil.rmtree(out)
    mpi = os.environ.get("SPH_MPIEXEC", "mpirun")
    cmd = [mpi, "--allow-run-as-root", "--oversubscribe", "-np", str(ranks), engine, "run", case, "--out", out,
           "--quiet"] if ranks > 1 else [engine, "run", case, "--out", out, "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        print(p.stdout[-2000:], p.stderr[-2000:])
    return p.returncode


def flume_metrics(rep):
    """The accuracy_target metrics of the flume from a waves.flume_report."""
    g = [v for n, v in rep["gauges"].items() if n.startswith("eta_")]
    out = {"wave_a1_err": max(abs(v["a1_err"]) for v in g),
           "wave_a2_err": max(abs(v["a2_err"]) for v in g),
           "wave_phase_T": max(abs(v["phase_err_T"]) for v in g)}
    if "decay_per_L" in rep:
        out["wave_decay_per_L"] = max(rep["decay_per_L"], 0.0)
    if "reflection" in rep:
        out["wave_reflection"] = rep["reflection"]["Kr"]
    return out


def analysis(engine, work):
    return waves.selftest() == 0


def flume(engine, work):
    out = os.path.join(work, "flume")
    rc = run_engine(engine, FLUME, out, FLUME_CI_SETS)
    ok = check(rc == 0, f"the CI-sized flume runs (exit {rc})")
    if not ok:
        return False
    rep = waves.flume_report(out, periods=FLUME_CI_PERIODS)
    print(json.dumps(rep, indent=1))
    m = flume_metrics(rep)
    for name, bound in FLUME_CI.items():
        ok &= check(name in m and m[name] <= bound, f"{name} = {m.get(name, float('nan')):.4f} <= {bound}")
    s = rep.get("summary", {})
    ok &= check(s.get("lost_particles") == 0, f"no particle lost ({s.get('lost_particles')})")
    # Issue 13: no fluid particle crosses the paddle or a tank wall (both were 25-989 and 246-5,455 a
    # run before the paddle's dry foot and the walls' even lattice, 2026-12-24).
    ok &= check(s.get("solid_crossings") == 0, f"no solid crossing ({s.get('solid_crossings')})")
    ok &= check(s.get("wall_reflections") == 0, f"no wall reflection ({s.get('wall_reflections')})")
    # Mass: every fluid particle is still there (constant particle mass), and the mean level stays put.
    dx = 0.05
    mean = max(abs(v["mean"]) for v in rep["gauges"].values())
    ok &= check(mean < 0.5 * dx, f"mean level at the gauges within dx/2 of still water ({mean:.4f} m)")
    # The paddle moved as its law says: the engine's paddle_x against waves.piston_law, whose full
    # second-order stroke is this script's own evaluation of the theory (depth integrals by quadrature).
    err = rep.get("paddle_motion_err", float("inf"))
    ok &= check(err < 1e-6, f"paddle displacement matches the {rep.get('second_order')} second-order piston law to {err:.2e} m")
    return ok


FOCUSED_NOPLATE = os.path.join(ROOT, "engine", "cases", "focused_wave_2d_noplate.json")
FOCUSED_PLATE = os.path.join(ROOT, "engine", "cases", "focused_wave_2d.json")
# CI size: the shipped 0.05 m, to 15 s (the crest reaches the focus at 14 s) and, with the plate, to 16 s (the
# pushes at the plate's tip and the crossings without the contact layer fall at 13.7-15.9 s).
FOCUSED_CI_SETS = ["output.snapshot_interval=0"]


def focused(engine, work):
    """The focused group at the shipped 0.05 m, 2 ranks: without the plate, the crest and its time at the focus
    against linear superposition (the case's accuracy_target); with it, no crossing, the incident group as
    without the plate, and the plate's horizontal load against the linear standing-wave load on its draft."""
    ok = True
    out = os.path.join(work, "noplate")
    rc = run_engine(engine, FOCUSED_NOPLATE, out, FOCUSED_CI_SETS + ["time.end=15"])
    if not check(rc == 0, f"the focused group without the plate runs (exit {rc})"):
        return False
    case = json.load(open(FOCUSED_NOPLATE))
    target = case["accuracy_target"]
    r = waves.focused_report(out, gauge="eta_focus")
    print(json.dumps(r, indent=1))
    # 0.918 of linear at +0.015 s, measured 2026-12-25 (0.035 m: 1.035, 0.025 m: 1.054; second order: +10-13 %)
    ok &= check(abs(r["crest_ratio"] - 1) <= target["focus_crest_err"],
                f"crest at the focus {r['crest']:.4f} m = {r['crest_ratio']:.3f} x linear, within {target['focus_crest_err']}")
    ok &= check(abs(r["time_err"]) <= target["focus_time_err"],
                f"crest time {r['crest_time']:.3f} s, {r['time_err']:+.3f} s from linear, within {target['focus_time_err']} s")
    r24 = waves.focused_report(out, gauge="eta_24")
    ok &= check(abs(r24["crest_ratio"] - 1) <= 0.1, f"at 24 m {r24['crest_ratio']:.3f} x linear, within 0.1 (0.971)")
    s = json.load(open(os.path.join(out, "summary.json")))
    ok &= check(s["solid_crossings"] + s["wall_reflections"] == 0 and s["lost_particles"] == 0,
                f"no crossing, reflection or lost particle ({s['solid_crossings']}, {s['wall_reflections']}, {s['lost_particles']})")

    out = os.path.join(work, "plate")
    rc = run_engine(engine, FOCUSED_PLATE, out, FOCUSED_CI_SETS + ["time.end=16"])
    if not check(rc == 0, f"the plate scene runs (exit {rc})"):
        return False
    s = json.load(open(os.path.join(out, "summary.json")))
    # issue 13's target: 9 crossings into the plate's tip at 13.7-15.4 s without the contact layer, 0 with it
    ok &= check(s["solid_crossings"] == 0 and s["wall_reflections"] == 0,
                f"no crossing into the plate or a wall ({s['solid_crossings']}, {s['wall_reflections']}; "
                f"{s.get('contact_pushes')} contact pushes)")
    r24p = waves.focused_report(out, gauge="eta_24")
    # (0.0729 against 0.0697 m, +4.6 %: the group's long leading components come back from the plate within the
    # crest's window at 24 m; the run without the plate has none of that)
    ok &= check(abs(r24p["crest_ratio"] / r24["crest_ratio"] - 1) <= 0.1,
                f"the incident crest at 24 m with the plate {r24p['crest']:.4f} m, within 10 % of without ({r24['crest']:.4f})")
    # The load: the linear standing-wave pressure of a fully reflected crest 2A on the draft D (kD small),
    # 2 rho g A D, bounds the load of a partly reflecting plate; its 50 ms mean peaks at 0.77 of it at 0.05 and
    # 0.025 m (182 and 180 N/m), at the crest's arrival.
    pc = json.load(open(FOCUSED_PLATE))
    plate = next(x for x in pc["solids"] if x["name"] == "plate")
    motion = next(x for x in pc["solids"] if x["name"] == "paddle")["motion"]
    draft = motion["depth"] - min(v[1] for v in plate["vertices"])
    f_ref = 2 * 1000.0 * 9.81 * motion["amplitude"] * draft
    rp = waves.focused_report(out, gauge="eta_26885")
    peak = rp["plate_fx_max_50ms"]
    ok &= check(0.5 * f_ref <= peak <= 1.0 * f_ref,
                f"plate_fx 50 ms peak {peak:.1f} N/m = {peak / f_ref:.2f} x 2 rho g A D ({f_ref:.0f} N/m), within 0.5-1.0")
    gz = waves.load_gauges(os.path.join(out, "gauges.csv"))
    import numpy as np
    t_peak = float(gz["t"][int(np.nanargmax(gz["plate_fx"]))])
    ok &= check(abs(t_peak - motion["focus_time"]) < 1.5,
                f"the load's largest value at {t_peak:.2f} s, as the group passes (focus at {motion['focus_time']} s)")
    return ok


CHECKS = {"analysis": analysis, "flume": flume, "focused": focused}


def main(argv):
    if len(argv) != 4 or argv[2] not in CHECKS:
        print(__doc__)
        return 2
    os.makedirs(argv[3], exist_ok=True)
    return 0 if CHECKS[argv[2]](argv[1], argv[3]) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
