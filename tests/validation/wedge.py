"""The falling wedge (issue 14, seed §5.3) against Zhao, Faltinsen & Aarsnes (1996).

Reads a run's gauges.csv (columns wedge_v, upward, and wedge_fy, N/m) and the by-eye readings in
../shared/reference/wedge_zhao1996_{force,velocity}_byeye.csv (+-250 N on the 0.2 m measuring
section, +-0.05 m/s). The measured force is on a 0.2 m long section of a 2D-like rig: it is
divided by 0.2 m to compare with the 2D run's force per metre. Metrics (t after keel contact):

  v20, v20_err        downward velocity at t = 0.02 s, minus the measured 5.02 m/s
  peak, peak_err      maximum of the force's running mean (window 2 ms, centred: the time
                      resolution of the by-eye readings, 2.5 ms apart) over [5, 25] ms, N/m,
                      relative to the measured 5150 N / 0.2 m = 25,750 N/m. (With a 1 ms window
                      the dx = 0.01 m run's peak is a 1 ms burst at 7.8 ms, README.)
  peak_time, peak_time_err   when, minus the measured 14.5 ms (s)
  drop                running mean at 22.5 ms over the peak (measured: about 2100/5150 = 0.41);
                      the force's drop after flow separation at the knuckles
  noise, noise_rel    RMS of the force about its running mean over [2, 25] ms, N/m, and over the peak
  f_rms_err           RMS over the reference times in [2.5, 25] ms of (running mean - F_meas/0.2)/peak_meas
  v_rms_err           RMS over the reference times of v_run - v_meas (m/s)
  impulse_20ms, impulse_20ms_meas, impulse_20ms_bem
                      the force's integral over [0, 20] ms (N s/m): the run's, the measured section's
                      and the paper's 2D nonlinear BEM solution's (F_nonlin_bem / 0.2 m)
  impulse_bins        the same three over [0, 5], [5, 10], [10, 15] and [15, 20] ms
  v20_implied         v(20 ms) that each impulse gives the run's mass, v0 + g t - I / m: the run's, the
                      measured section's, the BEM's as read, and the BEM's with its own deceleration
                      (its force scaled by (v / v_meas)^2, slamming force going as V^2, iterated), and
                      the impulse the measured velocity drop needs ("needed_impulse")

Usage: wedge.py RUN_DIR [--json OUT.json]; prints the metrics as JSON. Needs python3-numpy: run
with /usr/bin/python3.
"""
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.environ.get("SPH_SHARED_DIR", os.path.join(HERE, "..", "..", "..", "shared"))
SECTION = 0.2  # m, the measuring section of the rig
V20_MEAS, PEAK_MEAS, PEAK_T_MEAS = 5.02, 5150.0 / SECTION, 0.0145
WINDOW = 0.002  # s, running mean of the force


def read_csv(path):
    lines = [l for l in open(path) if not l.startswith("#")]
    return np.genfromtxt(lines, delimiter=",", names=True)


def reference(bem=False):
    ref = os.path.join(SHARED, "reference")
    f = read_csv(os.path.join(ref, "wedge_zhao1996_force_byeye.csv"))
    v = read_csv(os.path.join(ref, "wedge_zhao1996_velocity_byeye.csv"))
    if bem:
        return f["t_s"], f["F_nonlin_bem_N"] / SECTION
    return f["t_s"], f["F_meas_N"] / SECTION, v["t_s"], v["V_meas_m_s"]


def integral(t, y, a, b):
    """The trapezoidal integral of y(t) over [a, b] (b within the samples)."""
    m = (t > a) & (t < b)
    tt = np.concatenate([[a], t[m], [b]])
    return float(np.trapz(np.interp(tt, t, y), tt))


def impulses(t, f, mass, v0, g=9.81, until=0.02):
    """The run's, the measured section's and the 2D BEM's impulses over [0, until] and in 5 ms bins,
    and the v(until) each implies for this mass (the consistency of force and velocity)."""
    tf, ff, tv, vv = reference()
    tb, fb = reference(bem=True)
    edges = np.arange(0.0, until + 1e-12, 0.005)
    bins = {name: [integral(tt, yy, a, b) for a, b in zip(edges[:-1], edges[1:])]
            for name, tt, yy in (("run", t, f), ("meas", tf, ff), ("bem", tb, fb))}
    total = {name: sum(v) for name, v in bins.items()}
    # The BEM was driven by the measured velocity; with its own deceleration its force would scale
    # as (v / v_meas)^2: iterate v(t) = v0 + g t - ∫F/m to a fixed point.
    vm = np.interp(tb, tv, vv)
    vb = np.full_like(tb, v0)
    for _ in range(60):
        fs = fb * (vb / vm) ** 2
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (fs[1:] + fs[:-1]) * np.diff(tb))])
        vb = v0 + g * tb - cum / mass
    implied = {name: v0 + g * until - total[name] / mass for name in total}
    implied["bem_self_decelerated"] = float(np.interp(until, tb, vb))
    implied["needed_impulse"] = (v0 + g * until - float(np.interp(until, tv, vv))) * mass
    return total, bins, implied


def running_mean(t, y, window):
    out = np.empty_like(y)
    for i, ti in enumerate(t):
        m = np.abs(t - ti) <= 0.5 * window
        out[i] = y[m].mean()
    return out


def metrics(run_dir, body="wedge", window=WINDOW):
    g = np.genfromtxt(os.path.join(run_dir, "gauges.csv"), delimiter=",", names=True)
    t = g["t"]
    v = -g[body + "_v"]  # downward
    f = g[body + "_fy"]
    fm = running_mean(t, f, window)
    out = {}
    out["v20"] = float(np.interp(0.02, t, v))
    out["v20_err"] = out["v20"] - V20_MEAS
    w = (t >= 0.005) & (t <= 0.025)
    k = np.argmax(np.where(w, fm, -np.inf))
    out["peak"] = float(fm[k])
    out["peak_err"] = out["peak"] / PEAK_MEAS - 1
    out["peak_time"] = float(t[k])
    out["peak_time_err"] = out["peak_time"] - PEAK_T_MEAS
    out["drop"] = float(np.interp(0.0225, t, fm) / out["peak"]) if t[-1] >= 0.0225 else None
    n = (t >= 0.002) & (t <= 0.025)
    out["noise"] = float(np.sqrt(np.mean((f[n] - fm[n]) ** 2)))
    out["noise_rel"] = out["noise"] / out["peak"]
    tf, ff, tv, vv = reference()
    m = (tf >= 0.0025) & (tf <= min(0.025, t[-1]))
    out["f_rms_err"] = float(np.sqrt(np.mean(((np.interp(tf[m], t, fm) - ff[m]) / PEAK_MEAS) ** 2)))
    m = tv <= t[-1]
    out["v_rms_err"] = float(np.sqrt(np.mean((np.interp(tv[m], t, v) - vv[m]) ** 2)))
    # The momentum the run's force gave over [0, 20] ms against the rig's measured velocity drop:
    # (∫F dt)/m - g t = Δv (the digitiser's consistency check of the data).
    s = json.load(open(os.path.join(run_dir, "summary.json")))
    for solid in s.get("resolved_case", {}).get("solids", []):
        if solid["name"] == body:
            mass = solid["motion"]["mass"]
            v0 = -solid["motion"]["velocity"][1]
            if t[-1] >= 0.02:
                total, bins, implied = impulses(t, f, mass, v0)
                out["impulse_20ms"] = total["run"]
                out["impulse_20ms_meas"] = total["meas"]
                out["impulse_20ms_bem"] = total["bem"]
                out["impulse_bins"] = bins
                out["v20_implied"] = implied
            out["mass"] = mass
    for key in ("solid_crossings", "solid_shift_reverts", "body_wall_contacts", "steps", "n_fluid",
                "core_us_per_particle_step", "step_loop_time_s", "ranks"):
        if key in s:
            out[key] = s[key]
    return out


if __name__ == "__main__":
    res = metrics(sys.argv[1], window=float(sys.argv[sys.argv.index("--window") + 1]) if "--window" in sys.argv else WINDOW)
    if "--json" in sys.argv:
        with open(sys.argv[sys.argv.index("--json") + 1], "w") as fh:
            json.dump(res, fh, indent=1)
    print(json.dumps(res, indent=1))
