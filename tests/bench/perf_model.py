#!/usr/bin/python3
"""A performance model of sph-engine, calibrated on this machine (benchmark, not a test).

  perf_model.py calibrate [--build DIR] [--out DIR] [--steps N]
      compiles and runs tests/bench/pingpong.cpp (2 ranks, and 16 oversubscribed), then runs the
      engine on a still-water tank of the Stokes flume's depth (0.7 m of water, 1.4 m long) at
      three spacings on the grids [1,1], [2,1], [1,2] and [2,2]; writes OUT/calibration.json.
  perf_model.py predict --calibration FILE [--scaling FILE]... [--pingpong FILE]...
                        [--big3d FILE --big3d-coarse FILE --halo3d FILE [--whole3d SUMMARY]] [--json FILE] [--figure PNG]
      fits the model, validates it against the scaling.sh runs given (critical path, halo
      sizes, and the 2-rank wall time per step), predicts the seed's weak and strong scaling
      (§5.4, Figs. 21-22) at 60..1,920 ranks, and the wall time and core-hours of the seed's 3D
      dam break (2 M particles, 2.5 s) and 18 M-particle wedge.
  perf_model.py sets ... / record ...   (used by tests/bench/scaling.sh: one definition of the
      resized flume and of a run's record)

The model (per rank and step; µs):
  compute   T_c = c_f n_f + c_w n_w + c_h n_h             (fluid, wall ghosts, halo copies;
            least squares over every rank of the calibration runs, from summary.json sph_cpu)
  messages  T_m = Σ_exchanges (n_nbrs α + bytes / β)       5 neighbour exchanges a step:
            migration, halo rebuild (n_h records of 2D+6 doubles), the state refresh (2D+3
            doubles per halo particle) and two gradient refreshes (D+1); α, β from the ping-pong
  reduction T_r = 2 ceil(log2 P) α                         one MPI_Allreduce (dt and verdict)
  balancer  T_b = (ceil(log2 P) α + P (1+2D) 8 B / β) / 10  one allgather per check, every 10 steps
  telemetry T_t = τ_1 P                                    rank 0 joins every rank's record text (each rank
                                                           formats its own) and writes the line
            (τ_0 + τ_1 P fitted on the calibration runs; τ_0 is there at any P and is left out)
  noise     T_n = σ T_c z(P)                               each step waits for its slowest rank:
            z(P) the expected maximum of P standard normals, σ the measured step-to-step
            coefficient of variation of one rank's SPH CPU time
  T(P) = mean_r T_c (the balancer equalises the compute) + max_r T_m + T_r + T_b + T_t + T_n
Halo geometry: n_h of a face = a ℓ / Δx (ℓ its length, a the halo depth in spacings) + b_v where
the face meets the floor (the deeper wall halo and the floor's ghosts) + b_s where it meets a side
wall; a diagonal neighbour adds a² (the corner square). a, b_v, b_s fitted on the calibration runs.
Assumptions: a still flume (no waves: the seed's 1,000 steps barely start them), uniform particle
spacing, the seed's own decomposition shape (see `geometry`), one rank per core, blocking
exchanges (no overlap), the network's α and β those measured here between two ranks on one node
(a cluster's inter-node α is larger: `alpha_break_even` says how large before it matters).
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DEPTH, HEIGHT, FLUME_LEN = 0.7, 1.0, 19.65  # Stokes flume: still-water depth, tank height, water length (m)
LAYERS = 3                                  # ghost layers: ceil(2h / dx) with h = 1.5 dx
SEED_RANKS = [60, 120, 240, 480, 960, 1920]
QUIET_CV = 0.02  # an assumed step-to-step noise for a dedicated node (sensitivity column only)
QUIET = {"cv": QUIET_CV, "tel_interval": 100}  # ... and telemetry.interval = 100 (a case key)
SEED_WEAK = {30000: 0.73, 100000: 0.86, 200000: 0.92}      # Fig. 21, e_w at 1,920 cores
SEED_STRONG = {2400000: 0.72, 15000000: 0.89, 38400000: 0.93}  # Fig. 22, e_s at 1,920 cores


# ----------------------------------------------------------------------------------------------
# The resized flume (one definition, used by scaling.sh and by the calibration)

def flume_sets(mode, size, ranks, steps, dx_weak=0.01, kind="flume", grid=None, length=None):
    """--set overrides for a run. weak: spacing dx_weak, length ranks*size*dx^2/depth, grid
    [ranks,1]; strong: the flume's 19.65 m, spacing sqrt(19.65*0.7/size), grid "auto"."""
    c0 = 10 * math.sqrt(9.81 * DEPTH)
    if mode == "weak":
        dx = dx_weak
        L = length or ranks * size * dx * dx / DEPTH
        g = grid or f"[{ranks},1]"
    else:
        L = length or FLUME_LEN
        dx = math.sqrt(L * DEPTH / size)
        g = grid or '"auto"'
    dt = 0.2 * 1.5 * dx / c0  # 0.2 h / c0: below the acoustic bound 0.5 h / c0
    s = [f"particle_spacing={dx:.9g}", f"time.dt={dt:.9g}", f"time.end={(steps - 0.5) * dt:.9g}",
         "output.snapshot_interval=0", f"output.gauge_interval={steps * dt * 10:.9g}", "gauges=[]",
         f"decomposition.grid={g}", "load_balance.measure=particles", "load_balance.initial=true",
         "load_balance.tolerance=0.001", f"load_balance.interval={steps + 10}"]
    if kind == "flume":
        # The model these scaling figures were measured with (README "Scaling"), h = 1.5 dx as the dt above
        # assumes: the shipped flume's h/dx 2.5 and alpha 0.001 are for its waves' accuracy (issue 13).
        s += ["physics.smoothing_ratio=1.5", "physics.alpha=0.01"]
        s += [f"tank.max.0={L:.9g}", f"fluid_blocks.0.max.0={L:.9g}",
              f"sponge.from={0.765 * L:.9g}", f"sponge.to={L:.9g}"]  # the flume's sponge: its last 23.5 %
    else:  # still water of the flume's shape, no paddle, no sponge
        s += ["tank.min=[0,0]", f"tank.max=[{L:.9g},{HEIGHT}]",
              f'fluid_blocks=[{{"min":[0,0],"max":[{L:.9g},{DEPTH}]}}]',
              f'fluid.sound_speed={{"factor":10,"reference_height":{DEPTH}}}']
    return s


def case_file(kind):
    return os.path.join(ROOT, "engine/cases", "stokes_flume_2d.json" if kind == "flume" else "still_water_2d.json")


def record(d, **meta):
    """One run's record from its summary.json and telemetry.ndjson."""
    s = json.load(open(f"{d}/summary.json"))
    tel = [json.loads(line) for line in open(f"{d}/telemetry.ndjson")]
    ranks = s["ranks"]
    halo, fluid = [0] * ranks, [0] * ranks
    for rec in tel[1:]:  # the first step also carries the initial build
        for r in rec["ranks"]:
            halo[r["rank"]] = max(halo[r["rank"]], r["n_halo"])
            fluid[r["rank"]] = r["n_fluid"]
    first = tel[0]["ranks"]
    rc = s["resolved_case"]
    out = dict(meta)
    out.update({
        "dx": rc["particle_spacing"], "grid": rc.get("decomposition", {}).get("grid"),
        "steps": s["steps"], "ranks": ranks, "n_fluid": s["n_fluid"], "n_wall": s["n_wall"],
        "step_loop_time_s": s["step_loop_time_s"], "wall_time_s": s["wall_time_s"],
        "critical_path_s": s["load_balance"]["critical_path_s"],
        "telemetry_time_s": s["telemetry"]["time_s"], "telemetry_records": s["telemetry"]["records"],
        "per_rank": [{"rank": r["rank"], "sph_time": r["sph_time"], "sph_cpu": r["sph_cpu"], "comm_time": r["comm_time"],
                      "comm_phases": r["comm_phases"], "n_fluid": fluid[r["rank"]] or first[r["rank"]]["n_fluid"],
                      "n_halo": halo[r["rank"]], "n_wall": first[r["rank"]]["n_wall"],
                      "bounds": first[r["rank"]]["bounds"]} for r in s["per_rank"]],
        "step_cpu": [[r["sph_cpu"] for r in rec["ranks"]] for rec in tel[1:]],
    })
    return out


def launcher(ranks):
    f = ["mpirun", "-np", str(ranks)]
    if ranks > (os.cpu_count() or 1):
        f.append("--oversubscribe")
    if os.geteuid() == 0:
        f.append("--allow-run-as-root")
    return f


# ----------------------------------------------------------------------------------------------
# Calibration runs

CAL_DX = [0.02, 0.01, 0.007]
CAL_GRIDS = [(1, 1), (2, 1), (1, 2), (2, 2)]
CAL_LEN = 1.4
CAL_TELEMETRY = (0.01, (8, 2))  # 16 oversubscribed ranks: only the telemetry's cost per rank is fitted on it


def calibrate(args):
    os.makedirs(args.out, exist_ok=True)
    pp = os.path.join(args.out, "pingpong")
    subprocess.run(["mpicxx", "-DOMPI_SKIP_MPICXX", "-O2", "-std=c++20", os.path.join(HERE, "pingpong.cpp"), "-o", pp],
                   check=True)
    # Three ping-pongs between 2 ranks (the best of their medians: the shared machine's load only
    # ever slows a message down), one among 16 oversubscribed ranks (as the 16-rank runs see it).
    ping = {}
    for n, k in ((2, 0), (2, 1), (2, 2), (16, 0)):
        j = os.path.join(args.out, f"pingpong_np{n}_{k}.json")
        subprocess.run(launcher(n) + [pp, "--json", j] + (["--reps", "40"] if n > 2 else []), check=True,
                       stdout=subprocess.DEVNULL)
        ping.setdefault(str(n), []).append(json.load(open(j)))
        print(f"  ping-pong {n} ranks: latency {ping[str(n)][-1]['latency_s'] * 1e6:.2f} µs, "
              f"bandwidth {ping[str(n)][-1]['bandwidth_Bps'] / 1e9:.2f} GB/s (load {os.getloadavg()[0]:.1f})", flush=True)
    runs = []
    engine = os.path.join(args.build, "bin/sph-engine")
    plan = [(dx, g) for dx in CAL_DX for g in CAL_GRIDS] + [CAL_TELEMETRY]
    for dx, (gx, gy) in plan:
        if True:
            r = gx * gy
            size = round(CAL_LEN * DEPTH / dx / dx)
            sets = flume_sets("weak", size, r, args.steps, dx_weak=dx, kind="still", grid=f"[{gx},{gy}]", length=CAL_LEN)
            d = os.path.join(args.out, f"cal_dx{dx}_g{gx}x{gy}")
            cmd = launcher(r) + [engine, "run", case_file("still"), "--out", d, "--quiet"]
            for s in sets:
                cmd += ["--set", s]
            load = os.getloadavg()[0]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            rec = record(d, mode="calibration", size=size, grid_xy=[gx, gy], length=CAL_LEN, load_avg_start=load)
            runs.append(rec)
            print(f"  dx {dx} grid [{gx},{gy}]: {rec['n_fluid']} fluid, halo per rank "
                  f"{[p['n_halo'] for p in rec['per_rank']]}, critical path {rec['critical_path_s']:.3f} s (load {load:.1f})",
                  flush=True)
    cal = {"pingpong": ping, "runs": runs, "steps": args.steps, "load_avg_end": os.getloadavg()[0]}
    json.dump(cal, open(os.path.join(args.out, "calibration.json"), "w"))
    print(f"calibration: {os.path.join(args.out, 'calibration.json')}")


# ----------------------------------------------------------------------------------------------
# Fit

def lstsq(rows, ys):
    import numpy as np
    A, y = np.array(rows, float), np.array(ys, float)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    pred = A @ coef
    return coef, pred


def fit(cal, extra_pingpong=()):
    p = {}
    ping2 = cal["pingpong"]["2"] + [json.load(open(f)) for f in extra_pingpong]
    ping16 = cal["pingpong"]["16"]
    p["alpha_s"] = min(x["latency_s"] for x in ping2)
    p["beta_Bps"] = max(x["bandwidth_Bps"] for x in ping2)
    p["alpha_oversubscribed_s"] = min(x["latency_s"] for x in ping16)
    p["allreduce16_oversubscribed_s"] = min(x["allreduce_s"] for x in ping16)
    tel_runs = cal["runs"]
    runs = [r for r in tel_runs if r["ranks"] <= 4]
    # Compute: per rank and step, T_c = c_f n_f + c_w n_w + c_h n_h (µs), least squares in
    # relative error (each rank-run weighs the same; an intercept came out negative, so none).
    # In these tanks the ghosts go nearly in proportion with the fluid, so under the shared
    # machine's noise c_w can come out negative: then it is dropped (c_w = 0, the walls' cost
    # folded into c_f, which overstates the cost of the seed's larger, relatively wall-poorer cases).
    rows, ys = [], []
    for r in runs:
        for q in r["per_rank"]:
            y = q["sph_cpu"] / r["steps"] * 1e6
            rows.append([q["n_fluid"] / y, q["n_wall"] / y, q["n_halo"] / y])
            ys.append(1.0)
    coef, pred = lstsq(rows, ys)
    p["wall_term_dropped"] = bool(coef[1] < 0)
    if coef[1] < 0:
        coef2, pred = lstsq([[x[0], x[2]] for x in rows], ys)
        coef = [coef2[0], 0.0, coef2[1]]
    p["cf_us"], p["cw_us"], p["ch_us"] = (float(c) for c in coef)
    p["compute_fit_rms_rel"] = float(math.sqrt(statistics.mean(((a - b) / b) ** 2 for a, b in zip(pred, ys))))
    # Halo geometry. [1,2]: one horizontal face the tank's width long (+ both side walls): a, b_s.
    # [2,1]: one vertical face the water's depth long (+ the floor): b_v with that a.
    h12 = [(CAL_LEN / r["dx"], statistics.mean(q["n_halo"] for q in r["per_rank"])) for r in runs if r["grid_xy"] == [1, 2]]
    coef, _ = lstsq([[x, 1.0] for x, _ in h12], [y for _, y in h12])
    p["halo_a"], b_two_sides = float(coef[0]), float(coef[1])
    p["halo_b_side"] = b_two_sides / 2
    h21 = [(DEPTH / r["dx"], statistics.mean(q["n_halo"] for q in r["per_rank"])) for r in runs if r["grid_xy"] == [2, 1]]
    p["halo_b_floor"] = statistics.mean(y - p["halo_a"] * x for x, y in h21)
    p["halo_a_vertical"] = float(lstsq([[x, 1.0] for x, _ in h21], [y for _, y in h21])[0][0])
    # Wall ghosts per rank per spacing of floor (or side wall) it holds: LAYERS deep, from [1,1].
    p["ghost_layers"] = LAYERS
    # Telemetry: rank 0's time per step (it joins every rank's record text and writes the line), τ0 + τ1 P.
    # (the median at each rank count first: one run of the shared machine can be 10x off)
    by = {}
    for r in tel_runs:
        by.setdefault(r["ranks"], []).append(r["telemetry_time_s"] / r["steps"])
    coef, _ = lstsq([[1.0, k] for k in sorted(by)], [statistics.median(by[k]) for k in sorted(by)])
    p["tau0_telemetry_s"], p["tau_telemetry_s"] = float(coef[0]), max(0.0, float(coef[1]))
    # Step-to-step noise of one rank's SPH CPU time (coefficient of variation), median over ranks/runs.
    cvs = []
    for r in runs:
        for k in range(r["ranks"]):
            xs = [s[k] for s in r["step_cpu"]]
            if len(xs) > 5:
                cvs.append(statistics.pstdev(xs) / statistics.mean(xs))
    p["noise_cv"] = statistics.median(cvs)
    p["calibration_load"] = [min(r["load_avg_start"] for r in runs), max(r["load_avg_start"] for r in runs)]
    return p


# ----------------------------------------------------------------------------------------------
# Model

def expected_max_normal(P):
    """E[max of P independent standard normals] by quadrature."""
    if P <= 1:
        return 0.0
    import numpy as np
    x = np.linspace(-8, 8, 8001)
    phi = np.exp(-x * x / 2) / math.sqrt(2 * math.pi)
    Phi = 0.5 * (1 + np.vectorize(math.erf)(x / math.sqrt(2)))
    return float(np.trapz(x * P * phi * Phi ** (P - 1), x))


def square_grid(P, Lx, Ly):
    """The most nearly square K x M split of Lx x Ly into P subdomains (as comm::auto_grid)."""
    best, score = (P, 1), float("inf")
    for k in range(1, P + 1):
        if P % k:
            continue
        m = P // k
        s = max(Lx / k, Ly / m) / min(Lx / k, Ly / m)
        if s < score - 1e-12:
            best, score = (k, m), s
    return best


def ranks_2d(p, K, M, Lx, Ly, dx, floor=True, sides=True):
    """Per-rank counts of a K x M split of Lx x Ly of water at spacing dx (balanced areas)."""
    nx, ny = Lx / K / dx, Ly / M / dx
    a = p["halo_a"]
    out = []
    for k in range(K):
        for m in range(M):
            nh, nbrs, nw = 0.0, 0, 0.0
            for dk, dm in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)):
                kk, mm = k + dk, m + dm
                if not (0 <= kk < K and 0 <= mm < M):
                    continue
                nbrs += 1
                if dk and dm:
                    nh += a * a
                elif dk:  # vertical face
                    nh += a * ny + (p["halo_b_floor"] if floor and m == 0 else 0)
                else:     # horizontal face
                    nh += a * nx + (p["halo_b_side"] if sides and k in (0, K - 1) else 0)
            if floor and m == 0:
                nw += LAYERS * nx
            if sides and k in (0, K - 1):
                nw += LAYERS * ny
            out.append({"n_f": nx * ny, "n_w": nw, "n_h": nh, "nbrs": nbrs})
    return out


def step_time(p, ranks, P, D=2, lb_interval=10, alpha=None, beta=None, noise=True, telemetry=True, cv=None, tel_interval=1):
    """Model step time (s) and its terms, for per-rank counts `ranks` on P ranks."""
    alpha = p["alpha_s"] if alpha is None else alpha
    beta = p["beta_Bps"] if beta is None else beta
    tc = [(p["cf_us"] * r["n_f"] + p["cw_us"] * r["n_w"] + p["ch_us"] * r["n_h"]) * 1e-6 for r in ranks]
    comp = statistics.mean(tc)
    halo_extra = statistics.mean(p["ch_us"] * r["n_h"] * 1e-6 for r in ranks)
    rec, state, grad = (2 * D + 6) * 8, (2 * D + 3) * 8, (D + 1) * 8
    msgs = max(5 * r["nbrs"] * alpha for r in ranks) if P > 1 else 0.0
    byts = max(r["n_h"] * (rec + state + 2 * grad) / beta for r in ranks) if P > 1 else 0.0
    lg = math.ceil(math.log2(P)) if P > 1 else 0
    red = 2 * lg * alpha
    lb = (lg * alpha + P * (1 + 2 * D) * 8 / beta) / lb_interval if P > 1 else 0.0
    tel = p["tau_telemetry_s"] * P / tel_interval if telemetry else 0.0
    nz = (p["noise_cv"] if cv is None else cv) * comp * expected_max_normal(P) if noise else 0.0
    terms = {"compute": comp - halo_extra, "halo_compute": halo_extra, "latency": msgs, "bandwidth": byts,
             "reduction": red, "balancer": lb, "telemetry": tel, "noise": nz}
    return sum(terms.values()), terms


def seed_weak(p, n, P, dx=0.004, **kw):
    L = P * n * dx * dx / DEPTH
    return step_time(p, ranks_2d(p, P, 1, L, DEPTH, dx), P, **kw)


def seed_strong(p, N, P, **kw):
    dx = math.sqrt(FLUME_LEN * DEPTH / N)
    K, M = square_grid(P, FLUME_LEN, DEPTH)
    return step_time(p, ranks_2d(p, K, M, FLUME_LEN, DEPTH, dx), P, **kw)


def limiting(terms):
    """The two largest overhead terms (everything but the owned particles' compute)."""
    over = sorted(((v, k) for k, v in terms.items() if k != "compute"), reverse=True)
    return f"{over[0][1]}, then {over[1][1]}"


# ----------------------------------------------------------------------------------------------
# Predict

def predict(args):
    cal = json.load(open(args.calibration))
    p = fit(cal, args.pingpong or ())
    out = {"parameters": p}
    P = print
    P("## Calibrated parameters (this machine)")
    P(f"compute per rank-step: fluid {p['cf_us']:.3f} + wall ghost {p['cw_us']:.3f}{' (dropped: negative)' if p['wall_term_dropped'] else ''} + "
      f"halo copy {p['ch_us']:.3f} µs per particle (fit rms {p['compute_fit_rms_rel']:.1%} over "
      f"{sum(r['ranks'] for r in cal['runs'] if r['ranks'] <= 4)} rank-runs; load {p['calibration_load'][0]:.1f}-{p['calibration_load'][1]:.1f})")
    P(f"halo per face: {p['halo_a']:.2f} x length/dx (vertical faces: {p['halo_a_vertical']:.2f}) + {p['halo_b_floor']:.0f} at the floor "
      f"+ {p['halo_b_side']:.0f} at a side wall; corner {p['halo_a'] ** 2:.1f}")
    P(f"ping-pong: latency {p['alpha_s'] * 1e6:.2f} µs, bandwidth {p['beta_Bps'] / 1e9:.2f} GB/s (2 ranks); "
      f"16 oversubscribed: latency {p['alpha_oversubscribed_s'] * 1e6:.1f} µs, allreduce {p['allreduce16_oversubscribed_s'] * 1e6:.0f} µs")
    P(f"telemetry on rank 0: {p['tau0_telemetry_s'] * 1e6:.1f} µs per step + {p['tau_telemetry_s'] * 1e6:.2f} µs per rank-record; "
      f"step noise cv {p['noise_cv']:.3f}")

    # --- validation against scaling.sh runs
    val = []
    for f in args.scaling or []:
        for line in open(f):
            r = json.loads(line)
            ranks = [{"n_f": q["n_fluid"], "n_w": q["n_wall"], "n_h": q["n_halo"]} for q in r["per_rank"]]
            tc = [(p["cf_us"] * x["n_f"] + p["cw_us"] * x["n_w"] + p["ch_us"] * x["n_h"]) * 1e-6 for x in ranks]
            # Σ over steps of the slowest rank: each rank's mean plus its noise, expected maximum (Monte Carlo).
            import numpy as np
            rng = np.random.default_rng(1)
            draws = np.array(tc)[None, :] * (1 + p["noise_cv"] * rng.standard_normal((4000, len(tc))))
            cp_pred = float(draws.max(axis=1).mean()) * r["steps"]
            cp_meas = r["critical_path_s"]
            # Halo from geometry: each rank's box against the model's faces (the engine's own bounds).
            v = {"mode": r["mode"], "size": r["size"], "ranks": r["ranks"], "steps": r["steps"], "load": r.get("load_avg_start"),
                 "cp_pred_s": cp_pred, "cp_meas_s": cp_meas, "cp_ratio": cp_pred / cp_meas}
            if r["ranks"] > 1:
                nb = [2 if 0 < q["rank"] < r["ranks"] - 1 else 1 for q in r["per_rank"]]
                xr = [{"n_f": x["n_f"], "n_w": x["n_w"], "n_h": x["n_h"], "nbrs": b} for x, b in zip(ranks, nb)]
                t_model, terms = step_time(p, xr, r["ranks"], noise=False, telemetry=False)
                t_model = max(tc) + terms["latency"] + terms["bandwidth"] + terms["reduction"]
                v["wall_pred_ms"] = t_model * 1e3
                v["wall_meas_ms"] = r["step_loop_time_s"] / r["steps"] * 1e3
                comm = [q["comm_time"] / r["steps"] * 1e3 for q in r["per_rank"]]
                v["comm_meas_ms"] = max(comm)
                v["comm_pred_ms"] = (terms["latency"] + terms["bandwidth"] + terms["reduction"]) * 1e3
                # The halo model against this run's measured halos (its grids are one row: faces are
                # vertical, a * depth / dx + b_floor each; the paddle's end is left out).
                face = p["halo_a"] * DEPTH / r["dx"] + p["halo_b_floor"]
                v["halo_pred_mean"] = statistics.mean(face * b for b in nb[1:])
                v["halo_meas_mean"] = statistics.mean(q["n_halo"] for q in r["per_rank"][1:])
            val.append(v)
    if val:
        P("\n## Validation: model against measured runs (tests/bench/scaling.sh)")
        P("| run | ranks | steps | load | critical path predicted (s) | measured (s) | ratio | wall ms/step predicted | measured | "
          "comm ms/step predicted (no waiting) | measured (incl. waiting) | halo per rank predicted (ranks 1..) | measured |")
        P("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for v in val:
            w = (f"{v['wall_pred_ms']:.2f} | {v['wall_meas_ms']:.2f} | {v['comm_pred_ms']:.3f} | {v['comm_meas_ms']:.2f} | "
                 f"{v['halo_pred_mean']:.0f} | {v['halo_meas_mean']:.0f}"
                 if "wall_pred_ms" in v else "– | – | – | – | – | –")
            P(f"| {v['mode']} {v['size']} | {v['ranks']} | {v['steps']} | {v['load']:.1f} | {v['cp_pred_s']:.3f} | {v['cp_meas_s']:.3f} | "
              f"{v['cp_ratio']:.2f} | {w} |")
    out["validation"] = val

    # --- halo model against the calibration runs' own [2,2] (not used in the fit)
    P("\n## Halo model against the [2,2] calibration runs (not fitted)")
    for r in cal["runs"]:
        if r["grid_xy"] != [2, 2]:
            continue
        pred = ranks_2d(p, 2, 2, CAL_LEN, DEPTH, r["dx"])
        P(f"dx {r['dx']}: halo per rank predicted {statistics.mean(x['n_h'] for x in pred):.0f}, "
          f"measured {statistics.mean(q['n_halo'] for q in r['per_rank']):.0f} (per rank {[q['n_halo'] for q in r['per_rank']]})")

    # --- the seed's scaling tests
    res = {"weak": {}, "strong": {}}
    P("\n## Predicted weak scaling (Fig. 21): e_w = T(60) / T(P), the flume at dx = 0.004 m split [P, 1]")
    P(f"| per rank | " + " | ".join(str(x) for x in SEED_RANKS) + f" | seed at 1,920 | limiting terms at 1,920 | 1,920 with cv {QUIET_CV} | "
      "1,920 without noise | 1,920, cv 0.02, telemetry every 100 steps | α for the seed's e_w |")
    P("|---|" + "---|" * len(SEED_RANKS) + "---|---|---|---|---|---|")
    for n, seed in SEED_WEAK.items():
        T = {Pn: seed_weak(p, n, Pn) for Pn in SEED_RANKS}
        e = {Pn: T[60][0] / T[Pn][0] for Pn in SEED_RANKS}
        ab = break_even(lambda a: seed_weak(p, n, 60, alpha=a)[0] / seed_weak(p, n, 1920, alpha=a)[0], seed)
        eq = seed_weak(p, n, 60, cv=QUIET_CV)[0] / seed_weak(p, n, 1920, cv=QUIET_CV)[0]
        e0 = seed_weak(p, n, 60, noise=False)[0] / seed_weak(p, n, 1920, noise=False)[0]
        eqt = seed_weak(p, n, 60, **QUIET)[0] / seed_weak(p, n, 1920, **QUIET)[0]
        res["weak"][n] = {"e": e, "terms_1920": T[1920][1], "step_s_1920": T[1920][0], "alpha_break_even_s": ab,
                          "e_1920_quiet": eq, "e_1920_no_noise": e0, "e_1920_quiet_tel100": eqt}
        P(f"| {n // 1000}T | " + " | ".join(f"{e[x]:.3f}" for x in SEED_RANKS) + f" | {seed} | {limiting(T[1920][1])} | "
          f"{eq:.3f} | {e0:.3f} | {eqt:.3f} | {fmt_alpha(ab)} |")
    P("\n## Predicted strong scaling (Fig. 22): e_s = 60 T(60) / (P T(P)), the 19.65 m x 0.7 m flume, square subdomains")
    P("| total | " + " | ".join(str(x) for x in SEED_RANKS) + f" | seed at 1,920 | limiting terms at 1,920 | 1,920 with cv {QUIET_CV} | "
      "1,920 without noise | 1,920, cv 0.02, telemetry every 100 steps | α for the seed's e_s |")
    P("|---|" + "---|" * len(SEED_RANKS) + "---|---|---|---|---|---|")
    for N, seed in SEED_STRONG.items():
        T = {Pn: seed_strong(p, N, Pn) for Pn in SEED_RANKS}
        e = {Pn: 60 * T[60][0] / (Pn * T[Pn][0]) for Pn in SEED_RANKS}
        ab = break_even(lambda a: 60 * seed_strong(p, N, 60, alpha=a)[0] / (1920 * seed_strong(p, N, 1920, alpha=a)[0]), seed)
        eq = 60 * seed_strong(p, N, 60, cv=QUIET_CV)[0] / (1920 * seed_strong(p, N, 1920, cv=QUIET_CV)[0])
        e0 = 60 * seed_strong(p, N, 60, noise=False)[0] / (1920 * seed_strong(p, N, 1920, noise=False)[0])
        eqt = 60 * seed_strong(p, N, 60, **QUIET)[0] / (1920 * seed_strong(p, N, 1920, **QUIET)[0])
        res["strong"][N] = {"e": e, "terms_1920": T[1920][1], "step_s_1920": T[1920][0], "alpha_break_even_s": ab,
                            "e_1920_quiet": eq, "e_1920_no_noise": e0, "e_1920_quiet_tel100": eqt}
        P(f"| {N / 1e6:g}M | " + " | ".join(f"{e[x]:.3f}" for x in SEED_RANKS) + f" | {seed} | {limiting(T[1920][1])} | "
          f"{eq:.3f} | {e0:.3f} | {eqt:.3f} | {fmt_alpha(ab)} |")
    P("\nTerms at 1,920 ranks (ms per step):")
    P("| case | " + " | ".join(res["weak"][30000]["terms_1920"]) + " | total |")
    P("|---|" + "---|" * (len(res["weak"][30000]["terms_1920"]) + 1))
    for kind in ("weak", "strong"):
        for n, v in res[kind].items():
            name = f"weak {n // 1000}T" if kind == "weak" else f"strong {n / 1e6:g}M"
            P(f"| {name} | " + " | ".join(f"{x * 1e3:.3f}" for x in v["terms_1920"].values()) + f" | {v['step_s_1920'] * 1e3:.3f} |")
    out["seed_scaling"] = res

    if args.figure:
        figure(p, res, args.figure)

    # --- the seed's big runs
    if args.big3d and args.big3d_coarse and args.halo3d:
        out["big_runs"] = big_runs(p, json.load(open(args.big3d)), json.load(open(args.big3d_coarse)),
                                   json.load(open(args.halo3d)), P,
                                   json.load(open(args.whole3d)) if args.whole3d else None)
    if args.json:
        json.dump(out, open(args.json, "w"), indent=1, default=float)


def figure(p, res, path):
    """Predicted e_w and e_s against the ranks, beside the seed's values at 1,920 cores (Figs. 21b, 22b)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, kind, seed in ((axes[0], "weak", SEED_WEAK), (axes[1], "strong", SEED_STRONG)):
        for (n, v), c in zip(res[kind].items(), ("C0", "C1", "C2")):
            label = f"{n // 1000}T per rank" if kind == "weak" else f"{n / 1e6:g}M"
            ax.plot(SEED_RANKS, [v["e"][x] for x in SEED_RANKS], "o-", color=c, label=f"{label}: model, as measured here")
            if kind == "weak":
                q = [seed_weak(p, n, 60, **QUIET)[0] / seed_weak(p, n, x, **QUIET)[0] for x in SEED_RANKS]
            else:
                q = [60 * seed_strong(p, n, 60, **QUIET)[0] / (x * seed_strong(p, n, x, **QUIET)[0]) for x in SEED_RANKS]
            ax.plot(SEED_RANKS, q, "--", color=c, label=f"{label}: cv 0.02, telemetry / 100 steps")
            ax.plot([1920], [seed[n]], "*", color=c, markersize=14, markeredgecolor="k", label=f"{label}: seed at 1,920")
        ax.set_xscale("log", base=2)
        ax.set_xticks(SEED_RANKS, [str(x) for x in SEED_RANKS])
        ax.set_xlabel("cores (ranks)")
        ax.set_ylabel("weak efficiency e_w = T(60)/T(P)" if kind == "weak" else "strong efficiency e_s = 60 T(60) / (P T(P))")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
        ax.set_title("weak scaling (seed Fig. 21b)" if kind == "weak" else "strong scaling (seed Fig. 22b)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def fmt_alpha(a):
    return "never (below the seed's e at any α)" if a is None else (f"> {a * 1e6:.0f} µs" if a >= 1e-3 else f"{a * 1e6:.1f} µs")


def break_even(eff_of_alpha, target):
    """The latency α at which the predicted efficiency falls to `target` (None: already below)."""
    lo, hi = 0.0, 1e-3
    if eff_of_alpha(lo) < target:
        return None
    if eff_of_alpha(hi) > target:
        return hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if eff_of_alpha(mid) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def big_runs(p, b3, b3c, h3, P, whole3d=None):
    """Wall time and core-hours of the seed's 3D dam break and its 18 M wedge."""
    res = {}
    # 3D cost per particle-step: c_f3 n_f + c_w3 n_w fitted on two big3d.sh runs (first steps, CPU
    # time), the 1 M-fluid one (b3) and a coarse one (b3c, 0.05 m, where the ghosts outnumber the
    # fluid 4:1); times the ratio of a whole 2 s run at 0.05 m (whole3d: its summary.json, 1 rank;
    # without it the accuracy study's 12.58 core-µs per particle-step of the 2026-12-16 engine) to
    # b3c's first steps: over a run the flow wets more wall and the neighbour counts change.
    (cf3, cw3), _ = lstsq([[x["n_fluid"], x["n_wall"]] for x in (b3, b3c)],
                          [sum(x["step_cpu_s"]) / len(x["step_cpu_s"]) * 1e6 for x in (b3, b3c)])
    flow = (whole3d["core_us_per_particle_step"] if whole3d else 12.578) / b3c["cpu_us_per_particle_step"]
    dx3 = 0.01
    n3, P3 = 2.0e6, 96
    nw3 = b3["n_wall"] * (b3["dx"] / dx3) ** 2  # the walls' ghosts scale with their area
    c3 = (cf3 + cw3 * nw3 / n3) * flow
    # steps: the whole 2 s run at 0.05 m (the accuracy study: 4,565); dt scales with h.
    steps3 = (whole3d["steps"] if whole3d else 4565) * (0.05 / dx3) * (2.5 / 2.0)
    # 3D halo overhead on 96 ranks: 20,833 particles per rank, a cube of s = n^(1/3) spacings:
    # faces a3 s^2 each (6), edges a3^2 s (12), corners a3^3 (8), and w3 per spacing where a face
    # meets a wall. a3, w3 measured on two 3D runs (halo3d.json: one face through the column at
    # two spacings); the z-face run checks them. The 2 m x 1 m x 1 m column split into cubes
    # (6 x 4 x 4 at 96): a rank on the floor, a side wall or the back wall has 4 faces meeting it.
    n = n3 / P3
    s = n ** (1 / 3)
    xr = [r for r in h3["runs"] if r["face"].startswith("x")]
    (a, w3), _ = lstsq([[r["fluid_face_area_m2"] / r["dx"] ** 2, r["wall_perimeter_m"] / r["dx"]] for r in xr],
                       [r["n_halo"][0] for r in xr])
    zr = [r for r in h3["runs"] if r["face"].startswith("z")][0]
    z_pred = a * zr["fluid_face_area_m2"] / zr["dx"] ** 2 + w3 * zr["wall_perimeter_m"] / zr["dx"]
    KM, best = (P3, 1, 1), float("inf")  # the most nearly cubic K x M x N = P3 split of 2 x 1 x 1
    for k in range(1, P3 + 1):
        for m in range(1, P3 // k + 1):
            if P3 % (k * m):
                continue
            sides = (2.0 / k, 1.0 / m, 1.0 / (P3 // (k * m)))
            if max(sides) / min(sides) < best - 1e-12:
                KM, best = (k, m, P3 // (k * m)), max(sides) / min(sides)
    wall_faces = 4 * (1 / KM[1] + 2 / KM[2] + 1 / KM[0])  # floor, two side walls, the back wall
    nh = 6 * a * s * s + 12 * a * a * s + 8 * a ** 3 + wall_faces * w3 * s
    share_h = p["ch_us"] / p["cf_us"]  # a halo copy's cost relative to a fluid particle's, from 2D
    comp = c3 * n * (1 + share_h * nh / n) * 1e-6
    rec, state, grad = 12 * 8, 9 * 8, 4 * 8
    comm = 5 * 26 * p["alpha_s"] + nh * (rec + state + 2 * grad) / p["beta_Bps"] + 2 * math.ceil(math.log2(P3)) * p["alpha_s"]
    step = comp * (1 + p["noise_cv"] * expected_max_normal(P3)) + comm + p["tau_telemetry_s"] * P3
    wall = step * steps3
    res["dam_break_3d"] = {"halo_a3": a, "halo_w3": w3, "halo_z_check": [z_pred, zr["n_halo"][0]], "cost_core_us": c3, "steps": steps3, "halo_per_rank": nh, "step_s": step, "wall_h": wall / 3600,
                           "core_h": wall * P3 / 3600, "seed_wall_h": 15.6, "seed_core_h": 15.6 * 96}
    P("\n## The seed's big runs, predicted for our engine (1 thread per rank)")
    P(f"3D cost measured (CPU time, first steps): {b3['cpu_us_per_particle_step']:.2f} µs per fluid particle-step at "
      f"{b3['n_fluid']:,} fluid + {b3['n_wall']:,} ghosts (Δx = {b3['dx']} m), {b3c['cpu_us_per_particle_step']:.2f} at "
      f"{b3c['n_fluid']:,} + {b3c['n_wall']:,} (Δx = {b3c['dx']} m): fluid {cf3:.2f} + ghost {cw3:.2f} µs; at 0.01 m "
      f"({nw3:,.0f} ghosts) x {flow:.2f} for a whole run = {c3:.2f} core-µs per fluid particle-step")
    P(f"3D halo: {a:.2f} per spacing² of face + {w3:.1f} per spacing where a face meets a wall (two x-face runs); "
      f"the z-face run: {z_pred:,.0f} predicted, {zr['n_halo'][0]:,} measured; {KM[0]} x {KM[1]} x {KM[2]} cubes, "
      f"{wall_faces:.2f} wall-meeting faces per rank")
    P(f"3D dam break, 2 M fluid at Δx = 0.01 m, 2.5 s: {steps3:,.0f} steps; on 96 ranks {n:,.0f} fluid + {nh:,.0f} halo per rank, "
      f"{step:.2f} s per step: **{wall / 3600:.1f} h wall, {wall * P3 / 3600:,.0f} core-hours** (seed: 15.6 h, {15.6 * 96:,.0f} core-hours)")
    # Wedge (seed §5.3, Table 2 (c)): 2D, 3 m x 1.5 m of water at 0.0005 m = 18 M fluid, 0.005 s simulated.
    dxw, Pw, Nw = 0.0005, 1920, 3.0 * 1.5 / 0.0005 ** 2
    c0w = 10 * math.sqrt(9.81 * 1.5)
    dtw = 0.2 * 1.5 * dxw / (c0w + 6.15)  # our CFL dt with the wedge's 6.15 m/s entry speed
    stepsw = 0.005 / dtw
    K, M = square_grid(Pw, 3.0, 1.5)
    tw, terms = step_time(p, ranks_2d(p, K, M, 3.0, 1.5, dxw), Pw)
    wallw = tw * stepsw
    res["wedge_18M"] = {"steps": stepsw, "dt": dtw, "step_s": tw, "terms": terms, "wall_s": wallw, "core_h": wallw * Pw / 3600,
                        "seed_steps": 2000, "seed_dt": 2.5e-6}
    P(f"wedge, 18 M fluid (2D) at Δx = 0.0005 m, 0.005 s: dt {dtw:.2e} s (seed 2.5e-6), {stepsw:,.0f} steps; on 1,920 ranks "
      f"({K} x {M}) {tw * 1e3:.2f} ms per step (limiting overhead: {limiting(terms)}): **{wallw:.0f} s wall, "
      f"{wallw * Pw / 3600:.1f} core-hours** for the seed's 0.005 s")
    return res


# ----------------------------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("calibrate")
    c.add_argument("--build", default=os.path.join(ROOT, "build"))
    c.add_argument("--out", default=os.path.join(ROOT, "build", "perf_model"))
    c.add_argument("--steps", type=int, default=100)
    q = sub.add_parser("predict")
    q.add_argument("--calibration", required=True)
    q.add_argument("--scaling", action="append")
    q.add_argument("--big3d")
    q.add_argument("--pingpong", action="append", help="further 2-rank pingpong --json records (the best median is taken)")
    q.add_argument("--big3d-coarse", help="big3d.sh's record at 0.05 m (needed with --big3d)")
    q.add_argument("--halo3d", help="measured 3D halos (results/scaling/halo3d.json; needed with --big3d)")
    q.add_argument("--whole3d", help="summary.json of a whole dam_break_3d run at 0.05 m to 2 s, 1 rank "
                   "(the whole-run cost against the first steps'; default: the 2026-12-16 engine's 12.58 core-µs)")
    q.add_argument("--json")
    q.add_argument("--figure", help="PNG of the predicted efficiencies beside the seed's")
    s = sub.add_parser("sets")
    s.add_argument("mode")
    s.add_argument("size", type=int)
    s.add_argument("ranks", type=int)
    s.add_argument("steps", type=int)
    s.add_argument("dx", type=float)
    s.add_argument("kind")
    r = sub.add_parser("record")
    r.add_argument("dir")
    r.add_argument("meta", help="JSON object merged into the record")
    a = ap.parse_args()
    if a.cmd == "calibrate":
        calibrate(a)
    elif a.cmd == "predict":
        predict(a)
    elif a.cmd == "sets":
        print("\n".join(flume_sets(a.mode, a.size, a.ranks, a.steps, a.dx, a.kind)))
    else:
        print(json.dumps(record(a.dir, **json.loads(a.meta))))


if __name__ == "__main__":
    main()
