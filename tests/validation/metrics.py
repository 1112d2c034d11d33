"""Error metrics of a finished run against the independent references in ../shared/reference.

Every metric is defined here once; the study (study.py), the stability tests (stability.py) and
the README use these definitions. Runs are read from their output folder (summary.json with the
resolved case, gauges.csv, particles_*.h5). Needs Debian's python3-numpy and python3-h5py: run
with /usr/bin/python3.

Front (martin_moyce_2d and dam_break_2d): Martin & Moyce (1952) n^2 = 2, Table 2, as the distance
  the surge front has run from the column's toe, d/H, against t sqrt(g/H), H the column height
  (the front is driven by H: its speed tends to 2 sqrt(gH)). For martin_moyce_2d (the experiment's
  geometry) this is exactly x/H; for the seed's 2H x H column (n^2 = 1/2) it compares a wider
  column with the experiment's tall one, so part of the difference is the scene, not the code.
  All 15 points (t sqrt(g/H) <= 1.67) are used, up to where the run's front comes within 0.05H
  of the far wall:
    front_rms_H   RMS over the points of (d_run - d_exp)/H
    front_lead_H  mean of (d_run - d_exp)/H (positive: the run leads; gate-less codes lead)
Wall pressure (dam_break_2d), all as p/(rho g H), time as t sqrt(g/H):
    plateau       mean of the low sensor (0.19H; Buchner's probe, ~0.2H) over [3, 5]
    plateau_err   plateau minus the mean of Buchner's experiment over [3, 5]
    noise         RMS of the low sensor about its running mean (window 0.2) over [3, 5]
    hf_energy     mean square of the same deviation over [2, 6]: the high-frequency energy
    impact_time_err  the time the low sensor's running mean (window 0.1) first exceeds 0.3,
                     minus the time Buchner's data first does (positive: late)
    impact_peak_err  the maximum of that running mean over [2, 3.5] minus Buchner's maximum there
                     (raw spikes are in p_min and p_max)
    p_rms_marrone    RMS of the running mean (window 0.1) of the upper sensor (0.267H, Marrone's
                     P1 as the reference file places it) minus Marrone's delta-SPH at H/dx = 320,
                     over [2, 6]; p_rms_marrone_low the same with the low sensor (the file warns
                     that the sensor elevations were not verified against the paper)
    p_min, p_max  the extremes of both sensors over the run (boundedness of the impact)
Right-wall pressure profile (dam_break_2d and dam_break_3d: every pressure gauge on the right wall,
named p_wall_<height>, and the run-up gauge), p/(rho g H) and heights z/H:
    plateau_<height>  mean of that sensor over [3, 5] (plateau_019H is the plateau above)
    profile           [[z/H, plateau], ...] from the lowest sensor up
    profile_gradient  minus the least-squares slope of the plateaus against z/H over 0.01H..0.267H,
                      in rho g (hydrostatic: 1; the experiments the issue cites: about 0.5)
    plateau_0267H_err_marrone  plateau_0267H minus Marrone's delta-SPH (H/dx = 320) over [3, 5] at the
                      elevation the reference file gives it (0.267H, not verified against the paper)
    impact_peak_001H  maximum of the lowest sensor's running mean (window 0.1) over [2, 3.5]
    runup_max, runup_max_time  the highest run-up along the wall over [2, 6] (z/H) and when;
                      runup: [[t sqrt(g/H), z/H], ...] every 0.5 from 2.5 to 6
Still water (still_water_2d), over the last 10 % of the run against the first settled second
(t in [1, 2]):
    hydrostatic_err   |mean bottom pressure / (rho g h) - 1| at the end
    surface_drift_dx  |change of the surface elevation| / dx
Particle order (any case, from the final snapshot):
    min_pair_dx   the smallest fluid-fluid distance over the particle spacing (clumping)
    fragments     connected groups of fluid particles (links shorter than 1.5 dx) with at least
                  5 particles, and stray_particles, the particles in smaller groups (splashes)
"""
import csv
import glob
import json
import math
import os

import numpy as np

SHARED = os.environ.get("SPH_SHARED_DIR", os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared"))
REF = os.path.join(SHARED, "reference")


def read_ref(name):
    rows = list(csv.DictReader(l for l in open(os.path.join(REF, name)) if not l.startswith("#")))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def read_run(run):
    summary = json.load(open(os.path.join(run, "summary.json")))
    rows = list(csv.DictReader(open(os.path.join(run, "gauges.csv"))))
    gauges = {k: np.array([float(r[k]) if r[k] not in ("", "nan") else math.nan for r in rows]) for k in rows[0]}
    return summary, gauges


def finite_gauges(run):
    """Whether gauges.csv holds no NaN or Inf, except where a gauge reads NaN by design: an
    elevation gauge (the run-up along a wall) with no fluid at its line."""
    summary = json.load(open(os.path.join(run, "summary.json")))
    dry_ok = {g["name"] for g in summary["resolved_case"]["gauges"] if g["kind"] == "elevation"}
    for r in csv.DictReader(open(os.path.join(run, "gauges.csv"))):
        for k, v in r.items():
            x = float(v) if v != "" else math.nan
            if not math.isfinite(x) and not (k in dry_ok and math.isnan(x)):
                return False
    return True


def column(case):
    b = case["fluid_blocks"][0]
    a = b["max"][0] - b["min"][0]
    H = b["max"][1] - b["min"][1]
    g = math.sqrt(sum(c * c for c in case["gravity"]))
    return b, a, H, g


def front_comparison(case, gauges):
    """The front against Martin & Moyce (1952), n^2 = 2, at the reference's times: a list of
    (t sqrt(g/H), d/H of the reference, d/H of the run), d the distance run from the column's toe,
    up to the run's end or 0.05 H before its front meets the far wall."""
    b, a, H, g = column(case)
    ts = gauges["t"] * math.sqrt(g / H)
    disp = (gauges["front"] - b["max"][0]) / H  # how far the front has run from the column's toe
    to_wall = (case["tank"]["max"][0] - b["max"][0]) / H
    ref = read_ref("dambreak_front_martin_moyce_n2-2_table2.csv")
    ref_disp = ref["x_over_H"] - 0.5  # n^2 = 2: the toe starts at a = H/2
    out = []
    for t, d in zip(ref["t_sqrt_g_over_H"], ref_disp):
        if t > ts[-1]:
            break
        dr = float(np.interp(t, ts, disp))
        if dr > to_wall - 0.05:
            break
        out.append((float(t), float(d), dr))
    return out


def front_metrics(case, gauges):
    err = [dr - d for _, d, dr in front_comparison(case, gauges)]
    if not err:
        return {}
    e = np.array(err)
    return {"front_rms_H": float(np.sqrt(np.mean(e * e))), "front_lead_H": float(np.mean(e)), "front_points": len(err)}


def running_mean(t, p, width):
    """Centred running mean over a time window of the given width (gauges are uniform in t)."""
    dt = np.median(np.diff(t))
    w = max(1, int(round(width / dt)))
    if w % 2 == 0:
        w += 1
    kern = np.ones(w) / w
    pad = np.pad(p, (w // 2, w // 2), mode="edge")
    return np.convolve(pad, kern, mode="valid")


def pressure_metrics(case, gauges):
    _, _, H, g = column(case)
    rho = case["fluid"]["density"]
    names = [gg["name"] for gg in case.get("gauges", []) if gg["kind"] == "pressure"]
    low = next((n for n in names if n == "p_wall_019H"), None)
    high = next((n for n in names if n == "p_wall_0267H"), None)
    if low is None:
        return {}
    ts = gauges["t"] * math.sqrt(g / H)
    out = {}
    p = gauges[low] / (rho * g * H)
    if ts[-1] >= 5.0:
        win = (ts >= 3) & (ts <= 5)
        dev = p - running_mean(ts, p, 0.2)
        out["plateau"] = float(np.mean(p[win]))
        bu = read_ref("dambreak_pressure_buchner2002_P1_pysph.csv")
        bwin = (bu["t_sqrt_g_over_H"] >= 3) & (bu["t_sqrt_g_over_H"] <= 5)
        out["plateau_buchner"] = float(np.mean(bu["p_over_rho_g_H"][bwin]))
        out["plateau_err"] = out["plateau"] - out["plateau_buchner"]
        out["noise"] = float(np.sqrt(np.mean(dev[win] ** 2)))
        hf = (ts >= 2) & (ts <= 6)
        out["hf_energy"] = float(np.mean(dev[hf] ** 2))
    # the first impact on the low sensor against Buchner's experiment, on running means
    bu = read_ref("dambreak_pressure_buchner2002_P1_pysph.csv")
    bt, bp = bu["t_sqrt_g_over_H"], bu["p_over_rho_g_H"]
    sm = running_mean(ts, p, 0.1)
    iw, bw = (ts >= 2) & (ts <= 3.5), (bt >= 2) & (bt <= 3.5)
    if iw.any() and np.any(sm[iw] > 0.3):
        out["impact_time"] = float(ts[np.argmax(iw & (sm > 0.3))])
        out["impact_time_err"] = out["impact_time"] - float(bt[np.argmax(bw & (bp > 0.3))])
        out["impact_peak"] = float(np.max(sm[iw]))
        out["impact_peak_err"] = out["impact_peak"] - float(np.max(bp[bw]))
    extremes = [p]
    ma = read_ref("dambreak_pressure_marrone2011_deltaSPH_P1.csv")
    mt, mp = ma["t_sqrt_g_over_H"], ma["p_H320"]
    cw = (mt >= 2) & (mt <= min(6.0, ts[-1]))
    if cw.any():
        out["p_rms_marrone_low"] = float(np.sqrt(np.mean((np.interp(mt[cw], ts, sm) - mp[cw]) ** 2)))
    if high is not None:
        ph = gauges[high] / (rho * g * H)
        extremes.append(ph)
        if cw.any():
            smh = running_mean(ts, ph, 0.1)
            out["p_rms_marrone"] = float(np.sqrt(np.mean((np.interp(mt[cw], ts, smh) - mp[cw]) ** 2)))
    allp = np.concatenate(extremes)
    out["p_min"] = float(np.nanmin(allp))
    out["p_max"] = float(np.nanmax(allp))
    return out


PROFILE_FIT = (0.01, 0.267)  # the heights the profile's gradient is fitted over (z/H)


def profile_metrics(case, gauges):
    """The right-wall pressure profile: the plateau at every wall sensor, its vertical gradient, the
    run-up along the wall and the lowest sensor's first impact (see the module docstring)."""
    _, _, H, g = column(case)
    rho = case["fluid"]["density"]
    x_wall = case["tank"]["max"][0]
    wall = sorted((gg["position"][1] / H, gg["name"]) for gg in case.get("gauges", [])
                  if gg["kind"] == "pressure" and abs(gg["position"][0] - x_wall) < 1e-9 and gg["name"].startswith("p_wall_"))
    ts = gauges["t"] * math.sqrt(g / H)
    out = {}
    if len(wall) >= 2 and ts[-1] >= 5.0:
        win = (ts >= 3) & (ts <= 5)
        prof = []
        for z, name in wall:
            v = float(np.mean(gauges[name][win])) / (rho * g * H)
            out["plateau_" + name[len("p_wall_"):]] = v
            prof.append([z, v])
        out["profile"] = prof
        fit = [(z, v) for z, v in prof if PROFILE_FIT[0] - 1e-9 <= z <= PROFILE_FIT[1] + 1e-9]
        if len(fit) >= 2:
            out["profile_gradient"] = -float(np.polyfit([z for z, _ in fit], [v for _, v in fit], 1)[0])
        if "plateau_0267H" in out:
            ma = read_ref("dambreak_pressure_marrone2011_deltaSPH_P1.csv")
            tt = np.linspace(3, 5, 401)
            out["plateau_0267H_err_marrone"] = out["plateau_0267H"] - float(np.mean(np.interp(tt, ma["t_sqrt_g_over_H"], ma["p_H320"])))
    if wall:
        low = running_mean(ts, gauges[wall[0][1]] / (rho * g * H), 0.1)
        iw = (ts >= 2) & (ts <= 3.5)
        if iw.any():
            out["impact_peak_" + wall[0][1][len("p_wall_"):]] = float(np.max(low[iw]))
    if "runup" in gauges:
        r = gauges["runup"] / H
        rw = (ts >= 2) & (ts <= 6) & np.isfinite(r)
        if rw.any():
            k = int(np.argmax(np.where(rw, r, -np.inf)))
            out["runup_max"], out["runup_max_time"] = float(r[k]), float(ts[k])
            out["runup"] = [[t, float(np.interp(t, ts[np.isfinite(r)], r[np.isfinite(r)]))]
                            for t in np.arange(2.5, 6.01, 0.5) if t <= ts[-1]]
    return out


def still_water_metrics(case, gauges):
    if "p_bottom" not in gauges or "surface" not in gauges:
        return {}
    b = case["fluid_blocks"][0]
    h = b["max"][1] - b["min"][1]
    g = math.sqrt(sum(c * c for c in case["gravity"]))
    t = gauges["t"]
    end = t >= 0.9 * t[-1]
    early = (t >= 1) & (t <= 2)
    if not early.any():
        return {}
    p = float(np.mean(gauges["p_bottom"][end])) / (case["fluid"]["density"] * g * h)
    drift = abs(float(np.mean(gauges["surface"][end]) - np.mean(gauges["surface"][early])))
    return {"hydrostatic_err": abs(p - 1), "surface_drift_dx": drift / case["particle_spacing"]}


def final_snapshot(run):
    files = sorted(glob.glob(os.path.join(run, "particles_*.h5")))
    return files[-1] if files else None


def particle_order(run, dx):
    """min_pair_dx, fragments, stray_particles of the final snapshot (fluid particles only)."""
    import h5py

    f = final_snapshot(run)
    if f is None:
        return {}
    with h5py.File(f, "r") as h:
        x = np.array(h["position"])  # snapshots hold the fluid particles only
    x = x[np.all(np.isfinite(x), axis=1)]
    n, d = x.shape
    if n < 2:
        return {}
    # cell grid of size 1.5 dx: neighbours within 1.5 dx are in adjacent cells
    link = 1.5 * dx
    cell = np.floor((x - x.min(axis=0)) / link).astype(np.int64)
    dims = cell.max(axis=0) + 3
    key = np.zeros(n, dtype=np.int64)
    for a in range(d):
        key = key * dims[a] + (cell[:, a] + 1)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    dmin = math.inf
    offsets = np.array(np.meshgrid(*[[-1, 0, 1]] * d, indexing="ij")).reshape(d, -1).T
    strides = np.array([int(np.prod(dims[a + 1:])) for a in range(d)], dtype=np.int64)
    for off in offsets:
        shift = int(off @ strides)
        if shift < 0:
            continue
        lo = np.searchsorted(skey, skey + shift, side="left")
        hi = np.searchsorted(skey, skey + shift, side="right")
        for i_sorted in range(n):
            for j_sorted in range(lo[i_sorted], hi[i_sorted]):
                if shift == 0 and j_sorted <= i_sorted:
                    continue
                i, j = order[i_sorted], order[j_sorted]
                r = math.dist(x[i], x[j])
                dmin = min(dmin, r)
                if r < link:
                    ri, rj = find(i), find(j)
                    if ri != rj:
                        parent[ri] = rj
    roots = np.array([find(i) for i in range(n)])
    _, counts = np.unique(roots, return_counts=True)
    return {"min_pair_dx": dmin / dx, "fragments": int(np.sum(counts >= 5)), "stray_particles": int(np.sum(counts[counts < 5]))}


def wedge_metrics(run, case):
    """A falling wedge named "wedge" (wedge_entry_2d) against Zhao et al. (1996): wedge.py's metrics,
    prefixed wedge_ (the accuracy_target names wedge_v20_err, wedge_peak_err, wedge_peak_time_err)."""
    if not any(s.get("name") == "wedge" and s.get("motion", {}).get("kind") == "free" for s in case.get("solids", [])):
        return {}
    import wedge  # noqa: E402 (tests/validation/wedge.py, beside this file)
    keys = ("v20", "v20_err", "peak", "peak_err", "peak_time", "peak_time_err", "drop", "noise", "noise_rel",
            "f_rms_err", "v_rms_err", "solid_crossings", "solid_shift_reverts", "body_wall_contacts")
    w = wedge.metrics(run)
    return {"wedge_" + k: w[k] for k in keys if k in w}


def flume_metrics(run, case):
    """The Stokes flume (a regular-wave piston and the gauges eta_1L, eta_2L, eta_3L: stokes_flume_2d) over
    periods 5-10 after the ramp, as its accuracy_target names them (wave_a1_err, wave_a2_err, wave_phase_T,
    wave_decay_per_L, wave_reflection): waves.py's report, judged by wave_checks.flume_metrics."""
    if not any(s.get("motion", {}).get("kind") == "piston" for s in case.get("solids", [])):
        return {}
    if not any(g["name"] == "eta_1L" for g in case.get("gauges", [])):
        return {}
    import waves  # noqa: E402 (beside this file)
    import wave_checks  # noqa: E402
    try:
        rep = waves.flume_report(run, case)
    except ValueError:  # a run that ended before the window (unstable, or cut short)
        return {}
    m = wave_checks.flume_metrics(rep)
    m["wave_solid_crossings"] = rep.get("summary", {}).get("solid_crossings")
    return m


def focused_metrics(run, case):
    """A focused group (a piston_focused paddle and an elevation gauge eta_focus at its focus:
    focused_wave_2d_noplate) against linear superposition, as its accuracy_target names them:
    focus_crest_err = |crest / linear crest - 1|, focus_time_err = |crest time - linear's| (s)."""
    if not any(s.get("motion", {}).get("kind") == "piston_focused" for s in case.get("solids", [])):
        return {}
    if not any(g["name"] == "eta_focus" for g in case.get("gauges", [])):
        return {}
    import waves  # noqa: E402 (beside this file)
    r = waves.focused_report(run, case, gauge="eta_focus")
    return {"focus_crest_ratio": r["crest_ratio"], "focus_crest_err": abs(r["crest_ratio"] - 1),
            "focus_time_err": abs(r["time_err"])}


def crossings(run):
    """Fluid particles found inside a solid or mirrored back at a tank wall over the run (summary.json; the
    accuracy_target name `crossings`, issue 13: 0). Not a gauge metric: the service's accuracy API, which
    reads gauges.csv only, does not give it."""
    summary = json.load(open(os.path.join(run, "summary.json")))
    return int(summary.get("solid_crossings", 0)) + int(summary.get("wall_reflections", 0))


def run_metrics(run, order=False):
    summary, gauges = read_run(run)
    case = summary["resolved_case"]
    m = {}
    if any(gg["kind"] == "front" for gg in case.get("gauges", [])):
        m.update(front_metrics(case, gauges))
    m.update(pressure_metrics(case, gauges))
    m.update(profile_metrics(case, gauges))
    m.update(still_water_metrics(case, gauges))
    m.update(wedge_metrics(run, case))
    m.update(flume_metrics(run, case))
    m.update(focused_metrics(run, case))
    if order:
        m.update(particle_order(run, case["particle_spacing"]))
    return m
