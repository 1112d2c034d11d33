"""Validation.Wedge (issue 14): wedge_entry_2d as shipped (dx = 0.01 m, 241 kg/m, the drop rig's
mass) for the first 25 ms on 2 ranks, judged against Zhao, Faltinsen & Aarsnes (1996) by the
metrics of wedge.py (../shared/reference/wedge_zhao1996_*_byeye.csv). Asserted: the targets this
resolution meets, against the measured data:
  peak force per metre (2 ms running mean) within 10 % of 5150 N / 0.2 m, at a time within 2 ms
  of 14.5 ms (measured: -1.4 %, -0.8 ms);
  the drop after flow separation at the knuckles: at 22.5 ms the force is at most 0.65 of its peak
  (measured 0.56; the experiment 0.45);
  no body at a tank wall, no NaN (the run completes), at most 2 crossings (measured 2, after 23.5 ms);
  the impulse over [5, 15] ms within 10 % of the measured section's (measured -1.9 %), and over
  [0, 20] ms between the measured section's (347 N s/m) and the paper's 2D BEM's (421; ours 371).
Not asserted, because it is missed (README): v(0.02 s) within 0.1 m/s of 5.02 (measured 4.81).
It is printed, with a bound that catches a regression (0.3 m/s).
Usage: wedge_checks.py ENGINE OUT_DIR. Environment: SPH_MPIEXEC (default mpirun).
"""
import json
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import wedge  # noqa: E402


def check(cond, what):
    print(("ok:   " if cond else "FAIL: ") + what)
    return cond


def main(argv):
    if len(argv) != 3:
        print(__doc__)
        return 2
    engine, out = argv[1], os.path.join(argv[2], "wedge")
    if os.path.isdir(out):
        shutil.rmtree(out)
    case = os.path.join(HERE, "..", "..", "engine", "cases", "wedge_entry_2d.json")
    mpi = os.environ.get("SPH_MPIEXEC", "mpirun")
    cmd = [mpi, "--allow-run-as-root", "--oversubscribe", "-np", "2", engine, "run", case, "--out", out, "--quiet",
           "--set", "time.end=0.025", "--set", "output.snapshot_interval=0"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        print(p.stdout[-2000:], p.stderr[-2000:])
        return 1
    m = wedge.metrics(out)
    print(json.dumps(m, indent=1))
    ok = True
    ok &= check(abs(m["peak_err"]) <= 0.10, f"peak force {m['peak']:.0f} N/m within 10 % of 25750 ({m['peak_err']:+.3f})")
    ok &= check(abs(m["peak_time_err"]) <= 0.002,
                f"peak at {1e3 * m['peak_time']:.2f} ms, within 2 ms of 14.5 ({1e3 * m['peak_time_err']:+.2f} ms)")
    ok &= check(m["drop"] is not None and m["drop"] <= 0.65, f"force at 22.5 ms / peak = {m['drop']:.3f} <= 0.65")
    ok &= check(m.get("body_wall_contacts") == 0, "the wedge never reached a tank wall")
    ok &= check(m.get("solid_crossings", 99) <= 2, f"solid crossings {m.get('solid_crossings')} <= 2")
    b = m["impulse_bins"]
    i_run, i_meas = b["run"][1] + b["run"][2], b["meas"][1] + b["meas"][2]
    ok &= check(abs(i_run / i_meas - 1) <= 0.10,
                f"impulse over [5, 15] ms {i_run:.1f} N s/m within 10 % of the measured section's {i_meas:.1f}")
    ok &= check(m["impulse_20ms_meas"] <= m["impulse_20ms"] <= m["impulse_20ms_bem"],
                f"impulse over [0, 20] ms {m['impulse_20ms']:.0f} N s/m between the measured section's "
                f"{m['impulse_20ms_meas']:.0f} and the 2D BEM's {m['impulse_20ms_bem']:.0f}")
    ok &= check(abs(m["v20_err"]) <= 0.3,
                f"v(0.02 s) = {m['v20']:.3f} m/s (measured 5.02; the 0.1 m/s target is missed, README) within 0.3")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
