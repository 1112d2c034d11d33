#!/usr/bin/python3
"""CI-sized stability checks (ctest label validation): where methods fail, measured on runs short
enough for CI. The tolerances are argued in the README from the full study (study.py); each check
prints what it measured.
    stability_checks.py ENGINE CHECK WORKDIR
CHECK: delta_noise | shifting_order | dt_edge | still_water_long | impact_bounded | impact_3d | wall_profile
"""
import glob
import json
import os
import re
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import metrics  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DAM = os.path.join(ROOT, "engine", "cases", "dam_break_2d.json")
STILL = os.path.join(ROOT, "engine", "cases", "still_water_2d.json")
DAM3 = os.path.join(ROOT, "engine", "cases", "dam_break_3d.json")
# The study (results/accuracy_vs_cost.json) measures the 3D plateau 0.155 rho g H off Buchner's at
# H/dx = 10 (0.037 at H/dx = 20): this coarse check bounds it, it does not claim the target.
PLATEAU_3D_H10 = 0.25
# The right-wall pressure profile of an independent WCSPH code at H/dx = 80 (TrixiParticles.jl,
# validation/dam_break_2d/validation_reference_wcsph_80.json at commit 33795c7aa6ad: Adami dummy-particle
# walls, Molteni-Colagrossi diffusion, h = 2 dx, c0 = 20 sqrt(gH), alpha = 0.01; sensors on the right
# wall centred at 0.01H and 0.267H), its mean p/(rho g H) over t sqrt(g/H) in [3, 5] as read from that
# file here: the 201 samples i = 300..500 (dt sqrt(g/H) = 0.01) of pressure_P1 average 5680 Pa = 0.965
# rho g H (H = 0.6 m); pressure_P4 about 0.33 (summed by tens, +-0.02).
WCSPH_PLATEAU = {"plateau_001H": 0.965, "plateau_0267H": 0.33}
# H/dx = 25, to t sqrt(g/H) = 6 (first impact and the plateau window)
DAM_SETS = ["particle_spacing=0.04", "time.end=1.92", "output.gauge_interval=0.001", "output.snapshot_interval=0"]


def run(engine, case, out, sets):
    cmd = [engine, "run", case, "--out", out, "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    p = subprocess.run(cmd, capture_output=True, text=True)
    return p.returncode, p.stderr


def finite_outputs(out):
    import h5py
    import numpy as np
    if not metrics.finite_gauges(out):
        return False
    for f in glob.glob(os.path.join(out, "particles_*.h5")):
        with h5py.File(f, "r") as h:
            if not all(np.all(np.isfinite(np.array(h[k]))) for k in h):
                return False
    return True


def check(cond, what):
    print(("ok:   " if cond else "FAIL: ") + what)
    return cond


def delta_noise(engine, work):
    # Without the delta-SPH term the wall pressure is far noisier; at this resolution the run
    # even blows up, and must be reported as unstable (exit 3), never as silent NaN.
    rc_d, _ = run(engine, DAM, f"{work}/delta", DAM_SETS)
    rc_n, err = run(engine, DAM, f"{work}/nodelta", DAM_SETS + ["physics.delta_sph=0"])
    md, mn = metrics.run_metrics(f"{work}/delta"), metrics.run_metrics(f"{work}/nodelta")
    print(f"delta-SPH: exit {rc_d}, wall pressure {md.get('p_min'):.2f} .. {md.get('p_max'):.2f} rho g H, noise {md.get('noise')}")
    print(f"no delta:  exit {rc_n}, wall pressure {mn.get('p_min'):.2f} .. {mn.get('p_max'):.2f} rho g H, noise {mn.get('noise')}; {err.strip()}")
    ok = check(rc_d == 0, "the delta-SPH run completes")
    ok &= check(rc_n in (0, 3), "the run without delta-SPH completes or is reported unstable (exit 3)")
    ok &= check(finite_outputs(f"{work}/nodelta"), "no NaN or Inf in its outputs")
    # The noise (metrics.py: the RMS of the wall pressure about its running mean, as the README's stability
    # table gives it), not the extremes: two single samples, whose span moved from above 1.5x to 1.36x
    # when the walls' lattice changed (2026-12-24) while the noise ratio stayed 4.6x (0.230 against 0.049).
    ok &= check(mn["noise"] > 2 * md["noise"], f"wall-pressure noise without delta-SPH {mn['noise']:.3f} > 2 x {md['noise']:.3f} rho g H")
    return ok


def shifting_order(engine, work):
    # Without shifting the particle order degrades until the run fails at the impact: clumping is
    # measured on a shorter run (the front's run-up), then the full run must fail cleanly.
    short = ["particle_spacing=0.04", "time.end=0.6", "output.snapshot_interval=0"]
    run(engine, DAM, f"{work}/shift", short)
    run(engine, DAM, f"{work}/noshift", short + ["physics.shifting=false"])
    dx = 0.04
    a, b = metrics.particle_order(f"{work}/shift", dx), metrics.particle_order(f"{work}/noshift", dx)
    print(f"with shifting:    {a}")
    print(f"without shifting: {b}")
    # measured: 0.69 dx with shifting, 0.21 dx without (H/dx = 25, t = 0.6 s)
    ok = check(a["min_pair_dx"] > 0.5, "with shifting no pair comes closer than 0.5 dx")
    ok &= check(b["min_pair_dx"] < 0.5 * a["min_pair_dx"], "without shifting the closest pair is less than half as far (clumping)")
    rc, err = run(engine, DAM, f"{work}/noshift_long", DAM_SETS + ["physics.shifting=false"])
    print(f"without shifting to t sqrt(g/H) = 6: exit {rc}; {err.strip()}")
    ok &= check(rc in (0, 3), "completes or is reported unstable (exit 3)")
    if rc == 3:
        ok &= check(bool(re.search(r"at step \d+, t = .* particle \d+ at \(", err)), "the report names the step and the particle")
    ok &= check(finite_outputs(f"{work}/noshift_long"), "no NaN or Inf in its outputs")
    return ok


def dt_edge(engine, work):
    rc, err = run(engine, DAM, f"{work}/probe", ["particle_spacing=0.04", "time.dt=1"])
    m = re.search(r"exceeds the stability bound ([0-9.eE+-]+) s", err)
    ok = check(rc == 2 and m is not None, f"dt = 1 s is refused before the run (exit {rc}): {err.strip()}")
    if not m:
        return False
    bound = float(m.group(1))
    ok &= check(not os.path.exists(f"{work}/probe/gauges.csv"), "nothing was run")
    rc, err = run(engine, DAM, f"{work}/edge", ["particle_spacing=0.04", "time.end=1.92", f"time.dt={0.999 * bound:.9g}",
                                                "output.snapshot_interval=0.4"])
    s = json.load(open(f"{work}/edge/summary.json"))
    print(f"dt = 0.999 x {bound:.4g} s: exit {rc}, status {s['status']}, {s.get('error', '')}")
    ok &= check(rc in (0, 3) and s["status"] in ("completed", "unstable"), "stable, or reported unstable (exit 3)")
    if rc == 3:
        ok &= check("step" in s.get("error", "") and "particle" in s.get("error", ""), "the report names the step and the particle")
    ok &= check(finite_outputs(f"{work}/edge"), "no NaN or Inf written into the outputs")
    return ok


def still_water_long(engine, work):
    import numpy as np
    rc, err = run(engine, STILL, f"{work}/still", ["particle_spacing=0.05", "time.end=20", "output.gauge_interval=0.05",
                                                  "output.snapshot_interval=5"])
    s, g = metrics.read_run(f"{work}/still")
    dx, h, rho_g_h = 0.05, 0.5, 1000 * 9.81 * 0.5
    early, late = (g["t"] >= 2) & (g["t"] <= 4), g["t"] >= 18
    surf0, surf = float(np.mean(g["surface"][early])), float(np.mean(g["surface"][late]))
    pb = float(np.mean(g["p_bottom"][late])) / rho_g_h
    ke = float(np.max(g["kinetic_energy"][late]))
    print(f"exit {rc}; surface {surf0:.5f} m at t in [2, 4], {surf:.5f} m at [18, 20]; bottom pressure {pb:.4f} rho g h; "
          f"kinetic energy at most {ke:.3g} J/m over [18, 20]; wall reflections {s['wall_reflections']}, lost {s['lost_particles']}")
    ok = check(rc == 0, "20 s of still water complete")
    ok &= check(abs(surf - surf0) < 0.1 * dx, "no drift: the surface moves less than 0.1 dx between [2, 4] and [18, 20]")
    ok &= check(abs(surf - h) < 0.05 * dx, "the water line stays within 0.05 dx of 0.5 m")
    # measured 0.7 % (H/dx = 10, the case's default; the study's 5 s runs: 0.86 %)
    ok &= check(abs(pb - 1) < 0.02, "the bottom pressure stays within 2 % of rho g h")
    ok &= check(ke < 1e-4 * rho_g_h * h * 1.0, "the kinetic energy stays below 1e-4 of the potential-energy scale")
    ok &= check(s["wall_reflections"] == 0 and s["lost_particles"] == 0, "no particle entered a wall")
    return ok


def impact_bounded(engine, work):
    rc, _ = run(engine, DAM, f"{work}/impact", DAM_SETS[:-1] + ["output.snapshot_interval=0.96"])
    m = metrics.run_metrics(f"{work}/impact")
    print(f"exit {rc}; wall pressure {m['p_min']:.2f} .. {m['p_max']:.2f} rho g H; plateau {m.get('plateau'):.3f}")
    ok = check(rc == 0, "the impact run completes")
    # the study at H/dx = 25: -0.88 .. 3.37 rho g H, and up to 5.5 with a fixed dt at the CFL edge
    ok &= check(-6 < m["p_min"] and m["p_max"] < 6, "the wall pressure stays within +-6 rho g H")
    ok &= check(abs(m["plateau_err"]) < 0.1, "the plateau is within 0.1 rho g H of Buchner's")
    ok &= check(finite_outputs(f"{work}/impact"), "the outputs are finite")
    return ok


def impact_3d(engine, work):
    # The 3D dam break at H/dx = 10 through the impact and the run-up film on the right wall,
    # where the ghost MLS once extrapolated the film's density and the run blew up (t = 0.96 s).
    rc, err = run(engine, DAM3, f"{work}/impact3d", ["particle_spacing=0.1", "time.end=1.92", "output.gauge_interval=0.002",
                                                    "output.snapshot_interval=0.96"])
    m = metrics.run_metrics(f"{work}/impact3d")
    print(f"exit {rc}; wall pressure {m['p_min']:.2f} .. {m['p_max']:.2f} rho g H; plateau {m.get('plateau'):.3f}; "
          f"front RMS {m.get('front_rms_H'):.3f} H")
    ok = check(rc == 0, f"the 3D impact run completes {err.strip()}")
    ok &= check(-10 < m["p_min"] and m["p_max"] < 10, "the wall pressure stays within +-10 rho g H")
    ok &= check(m["front_rms_H"] <= 0.35, "the front is within the case's target, 0.35 H")
    ok &= check(abs(m["plateau_err"]) < PLATEAU_3D_H10, f"the plateau is within {PLATEAU_3D_H10} rho g H of Buchner's")
    ok &= check(finite_outputs(f"{work}/impact3d"), "the outputs are finite")
    return ok


def wall_profile(engine, work):
    # The pressure along the right wall after the impact, at five heights, so that a profile right
    # at one sensor only cannot pass: Buchner's experiment at ~0.2H, the independent WCSPH solution
    # at 0.01H and 0.267H, and the shape between them (falling with height, steeper than
    # hydrostatic where the floor flow turns up the wall). H/dx = 50 to t sqrt(g/H) = 5.2 (23 s here):
    # at H/dx = 25 the 0.01H sensor lies a quarter spacing above the floor and its plateau moved
    # 1.08-1.17 with rounding alone (builds that differ in the order of the pair sums, and time.cfl
    # 0.1999-0.2003: 1.091, 1.136, 1.114, 1.102); at H/dx = 50 it reads 1.039 and 1.049 (cfl 0.2 and
    # 0.2001).
    rc, _ = run(engine, DAM, f"{work}/profile", ["particle_spacing=0.02", "time.end=1.65", "output.gauge_interval=0.002",
                                                "output.snapshot_interval=0"])
    m = metrics.run_metrics(f"{work}/profile")
    prof = m.get("profile", [])
    print(f"exit {rc}; profile (z/H, plateau) {[(z, round(v, 3)) for z, v in prof]}; gradient {m.get('profile_gradient', float('nan')):.2f} rho g; "
          f"run-up max {m.get('runup_max', float('nan')):.2f} H at {m.get('runup_max_time', float('nan')):.2f}; "
          f"impact {m.get('impact_time', float('nan')):.2f}, peak {m.get('impact_peak', float('nan')):.2f}")
    ok = check(rc == 0, "the run completes")
    ok &= check([z for z, _ in prof] == [0.01, 0.1, 0.19, 0.267, 0.4], "the case has its five wall sensors")
    if not ok:
        return False
    ok &= check(all(a[1] > b[1] for a, b in zip(prof, prof[1:])), "the plateau falls with height at every sensor")
    ok &= check(abs(m["plateau_019H"] - m["plateau_buchner"]) < 0.05,
                f"0.19H: {m['plateau_019H']:.3f} within 0.05 of Buchner's {m['plateau_buchner']:.3f}")
    # measured at H/dx = 50: 1.04-1.05 and 0.33 (2026-12-24)
    for key, tol in (("plateau_001H", 0.15), ("plateau_0267H", 0.08)):
        ok &= check(abs(m[key] - WCSPH_PLATEAU[key]) < tol,
                    f"{key}: {m[key]:.3f} within {tol} of the independent WCSPH solution's {WCSPH_PLATEAU[key]}")
    ok &= check(m["plateau_04H"] < 0.2, f"0.4H: {m['plateau_04H']:.3f} < 0.2, above the turning flow (a thin run-up jet)")
    ok &= check(1.5 < m["runup_max"] < 3.0 and 3.5 < m["runup_max_time"] < 5.5,
                f"the run-up peaks at {m['runup_max']:.2f} H at t sqrt(g/H) = {m['runup_max_time']:.2f} (1.5..3 H, 3.5..5.5; measured 1.5..2.1 over the H/dx = 25 variants, 2.4..2.6 at H/dx = 50)")
    return ok


def wall_contact(engine, work):
    # The contact layer (physics.wall_contact, 0.1 dx by default) against none. The dam break at
    # H/dx = 25 to 2 s: without it, particles cross the right wall at the impact and are mirrored
    # back (53 on 2026-12-24); with it, none cross, the run is the same bit for bit until a particle
    # first comes within 0.1 dx of a wall (not before the front reaches the far wall), and the
    # plateau moves by little (0.002 at H/dx 50). Still water, where nothing comes that close, is
    # the same bit for bit.
    sets = ["particle_spacing=0.04", "output.gauge_interval=0.005", "output.snapshot_interval=0"]
    rc_on, _ = run(engine, DAM, f"{work}/on", sets)
    rc_off, _ = run(engine, DAM, f"{work}/off", sets + ["physics.wall_contact=0"])
    ok = check(rc_on == 0 and rc_off == 0, "both dam breaks complete")
    if not ok:
        return False
    son, goff = metrics.read_run(f"{work}/on"), metrics.read_run(f"{work}/off")
    (s_on, g_on), (s_off, g_off) = son, goff
    print(f"with the layer: {s_on['wall_reflections']} reflections, {s_on['contact_pushes']} pushes; "
          f"without: {s_off['wall_reflections']} reflections, {s_off['contact_pushes']} pushes")
    ok &= check(s_off["wall_reflections"] > 0 and s_off["contact_pushes"] == 0, "without the layer particles cross the walls")
    ok &= check(s_on["wall_reflections"] == 0 and s_on["contact_pushes"] > 0, "with it none crosses, and the layer acted")
    t_on, t_off = g_on["t"], g_off["t"]
    same = 0
    while same < min(len(t_on), len(t_off)) and all(g_on[k][same] == g_off[k][same] or (g_on[k][same] != g_on[k][same] and g_off[k][same] != g_off[k][same]) for k in g_on):
        same += 1
    t_same = t_on[same - 1] if same else 0.0
    ok &= check(t_same >= 0.6, f"the gauges are the same bit for bit up to t = {t_same:.3f} s (>= 0.6 s: the front is still on its way)")
    m_on, m_off = metrics.run_metrics(f"{work}/on"), metrics.run_metrics(f"{work}/off")
    ok &= check(abs(m_on["plateau"] - m_off["plateau"]) < 0.05,
                f"the 0.19H plateau moves by {m_on['plateau'] - m_off['plateau']:+.3f} rho g H (< 0.05)")
    still = ["time.end=1.0", "output.snapshot_interval=0"]
    rc1, _ = run(engine, STILL, f"{work}/still_on", still)
    rc2, _ = run(engine, STILL, f"{work}/still_off", still + ["physics.wall_contact=0"])
    with open(f"{work}/still_on/gauges.csv", "rb") as a, open(f"{work}/still_off/gauges.csv", "rb") as b:
        ok &= check(rc1 == 0 and rc2 == 0 and a.read() == b.read(), "still water is the same bit for bit with and without it")
    return ok


if __name__ == "__main__":
    engine, name, work = sys.argv[1], sys.argv[2], sys.argv[3]
    os.makedirs(work, exist_ok=True)
    sys.exit(0 if globals()[name](engine, work) else 1)
