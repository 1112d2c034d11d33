#!/usr/bin/python3
"""Wave analysis of the engine's gauges.csv (issue 13): the Stokes flume and the focused group.

Functions (importable; wave_checks.py and the README figures use them):
  load_gauges(path)                     -> {column: numpy array}
  surface_to_elevation(y, depth, y0=0)  -> eta: the engine's `elevation` gauge reports the free-surface HEIGHT
                                           (top fluid particle in a 2 dx strip + dx/2, tank coordinates), so
                                           eta = y - (y0 + depth).
  fit_harmonics(t, eta, omega, t0, t1)  -> mean, a[1..n], phase[1..n] for eta = mean + sum a_n cos(n w t - phase_n),
                                           least squares over [t0, t1]
  decay_per_wavelength(x, a, L)         -> relative height loss per wavelength from a log-linear fit of a(x)
  goda_suzuki(t, eta1, eta2, dl, k, omega, t0, t1) -> (a_incident, a_reflected, Kr), Goda & Suzuki (1976)
  crest(t, eta)                         -> (crest elevation, its time) with a parabolic refinement
  wave_number(omega, depth), stokes2(H, T, depth): the theory, written here independently of engine/physics/waves.cpp
  flume_report(run_dir, case)           -> every figure of the flume acceptance, as a dict
  focused_report(run_dir, case, gauge)  -> crest and time at a gauge against linear superposition
  snapshot_profile(run_dir, t0, t1)     -> a1 along the flume and its decay, the second harmonic split into
                                           bound and free waves, the bulk vorticity (from snapshots; h5py)

Run `waves.py selftest` for the checks on synthetic signals, `waves.py flume RUN_DIR [CASE]` or
`waves.py focused RUN_DIR [CASE] [GAUGE]` or `waves.py profile RUN_DIR T0 T1` for a run's figures as JSON, `waves.py plot-flume RUN PNG` and
`waves.py plot-focused RUN_NOPLATE RUN_PLATE PNG` for the figures.
Sources: Goda, Y. & Suzuki, Y. (1976), Estimation of incident and reflected waves in random wave experiments,
Proc. 15th ICCE, 828-845; formulas.md (Stokes-2); Dean & Dalrymple (1991).
"""
import csv
import json
import math
import os
import sys

import numpy as np

G = 9.81


# ---------------------------------------------------------------- theory (independent of the engine's C++)
def wave_number(omega, depth, g=G):
    """Root of omega^2 = g k tanh(k d) by Newton from the deep-water guess (relative 1e-14)."""
    if omega == 0:
        return 0.0
    k = max(omega * omega / g, omega / math.sqrt(g * depth))
    for _ in range(100):
        th = math.tanh(k * depth)
        f = g * k * th - omega * omega
        df = g * (th + k * depth * (1 - th * th))
        step = f / df
        k -= step
        if abs(step) < 1e-14 * k:
            break
    return k


def stokes2(H, T, depth, g=G):
    """Stokes-2 figures: k, L, omega, first amplitude H/2, bound second-harmonic amplitude."""
    omega = 2 * math.pi / T
    k = wave_number(omega, depth, g)
    c = 1 / math.tanh(k * depth)
    a2 = k * H * H / 16 * (3 * c ** 3 - c)
    cg = 0.5 * (1 + 2 * k * depth / math.sinh(2 * k * depth)) * omega / k
    return {"k": k, "L": 2 * math.pi / k, "omega": omega, "a1": H / 2, "a2": a2, "cg": cg,
            "ursell": H * (2 * math.pi / k) ** 2 / depth ** 3}


def biesel(kh):
    """Biesel's piston transfer function H/S = 4 sinh^2(kh) / (sinh 2kh + 2kh) (formulas.md section 2, m1)."""
    return 4 * math.sinh(kh) ** 2 / (math.sinh(2 * kh) + 2 * kh)


def madsen_stroke(H, T, depth, g=G):
    """Madsen's (1971) second-order stroke term (formulas.md section 2): the amplitude of sin(2 omega t)."""
    kh = wave_number(2 * math.pi / T, depth, g) * depth
    m1 = biesel(kh)
    return H * H / (32 * depth) * (3 * math.cosh(kh) / math.sinh(kh) ** 3 - 2 / m1)


def _evanescent(omega, depth, g, n):
    """The roots q_j of omega^2 = -g q tan(q h), j = 1..n, by bisection in ((j - 1/2) pi, j pi) / h."""
    c = omega * omega * depth / g
    out = []
    for j in range(1, n + 1):
        lo, hi = (j - 0.5) * math.pi, j * math.pi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if c + mid * math.tan(mid) < 0:
                lo = mid
            else:
                hi = mid
        out.append(0.5 * (lo + hi) / depth)
    return np.array(out)


def second_order_stroke(H, T, depth, g=G, modes=80, nq=1200):
    """The full second-order piston stroke for regular waves, (sin, cos) amplitudes of 2 omega t (m).

    An evaluation independent of the engine's (engine/physics/waves.cpp): the same second-order
    boundary-value problem, but every depth integral by Gauss-Legendre quadrature. First order: the
    progressive mode and `modes` evanescent ones, phi1 = sum A_j cosh(k_j (z+h)) e^{-i k_j x} e^{i w t};
    the bound second-order potential of each mode pair from the free-surface forcing; X2 such that the
    paddle condition phi2_x = X2_t - X1 phi1_xx at x = 0 puts nothing on the free progressive mode at
    2 omega. Madsen's term in the long-wave limit."""
    w = 2 * math.pi / T
    h = depth
    k = np.concatenate([[complex(wave_number(w, h, g))], -1j * _evanescent(w, h, g, modes)])
    X = -1j * H / 2 / biesel(k[0].real * h)
    norm = (h / 2) * (1 + np.sinh(2 * k * h) / (2 * k * h))
    A = -w * X * np.sinh(k * h) / (k ** 2 * norm)
    ch, sh = np.cosh(k * h), np.sinh(k * h)
    px, pz, p, q = -1j * k * A * ch, k * A * sh, A * ch, A * k ** 2 / ch
    R = -1j * w * (np.outer(px, px) + np.outer(pz, pz)) + 0.25j * w * (np.outer(p, q) + np.outer(q, p))
    kap = k[:, None] + k[None, :]
    B = R / (g * kap * np.sinh(kap * h) - 4 * w * w * np.cosh(kap * h))
    K = wave_number(2 * w, h, g)
    zq, wq = np.polynomial.legendre.leggauss(nq)
    z, wq = -h / 2 + zq * h / 2, wq * h / 2
    CK = wq * np.cosh(K * (z + h))
    bound = np.sum((-1j * kap * B) * (np.cosh(kap[..., None] * (z + h)) @ CK))
    paddle = 0.5 * X * np.sum(k ** 2 * A * (np.cosh(k[:, None] * (z + h)) @ CK))
    X2 = -(paddle - bound) / (2j * w * np.sum(CK))
    return float(-X2.imag), float(X2.real)


def piston_law(H, T, depth, t, ramp=0.0, second_order="full", g=G):
    """The regular-wave piston's displacement (engine/physics/waves.hpp): r (S0/2) sin(w t) + r^2 X2(t), r the
    C^2 ramp over `ramp` periods, X2 from `second_order` ("full", "madsen" or "none")."""
    omega = 2 * math.pi / T
    m1 = biesel(wave_number(omega, depth, g) * depth)
    s2, c2 = {"full": lambda: second_order_stroke(H, T, depth, g), "madsen": lambda: (madsen_stroke(H, T, depth, g), 0.0),
              "none": lambda: (0.0, 0.0)}[second_order]()
    t = np.asarray(t, dtype=float)
    s = np.clip(t / (ramp * T), 0, 1) if ramp > 0 else np.ones_like(t)
    r = s ** 3 * (10 - 15 * s + 6 * s * s)
    return r * H / m1 / 2 * np.sin(omega * t) + r * r * (s2 * np.sin(2 * omega * t) + c2 * np.cos(2 * omega * t))


# ---------------------------------------------------------------- signals
def load_gauges(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    data = np.array([[float(v) if v not in ("", "nan") else np.nan for v in r] for r in rows[1:] if r], dtype=float)
    return {name: data[:, i] for i, name in enumerate(head)}


def surface_to_elevation(y, depth, y0=0.0):
    return np.asarray(y, dtype=float) - (y0 + depth)


def _window(t, eta, t0, t1):
    t = np.asarray(t, dtype=float)
    eta = np.asarray(eta, dtype=float)
    m = (t >= t0) & (t <= t1) & np.isfinite(eta)
    if m.sum() < 8:
        raise ValueError("fewer than 8 samples in [%g, %g]" % (t0, t1))
    return t[m], eta[m]


def fit_harmonics(t, eta, omega, t0, t1, n=2):
    """Least squares eta = c + sum_{j=1..n} (A_j cos(j w t) + B_j sin(j w t)) over [t0, t1].
    Returns (c, amplitudes[n], phases[n], rms residual) with A cos + B sin = a cos(j w t - phase)."""
    tt, ee = _window(t, eta, t0, t1)
    cols = [np.ones_like(tt)]
    for j in range(1, n + 1):
        cols += [np.cos(j * omega * tt), np.sin(j * omega * tt)]
    M = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(M, ee, rcond=None)
    amps = [math.hypot(coef[2 * j - 1], coef[2 * j]) for j in range(1, n + 1)]
    phases = [math.atan2(coef[2 * j], coef[2 * j - 1]) for j in range(1, n + 1)]
    resid = ee - M @ coef
    return coef[0], amps, phases, float(np.sqrt(np.mean(resid ** 2)))


def wrap(phi):
    """Angle to (-pi, pi]."""
    return (phi + math.pi) % (2 * math.pi) - math.pi


def decay_per_wavelength(x, a, L):
    """Relative amplitude loss per wavelength, 1 - exp(-mu L), from a least-squares fit of log a = c - mu x."""
    x = np.asarray(x, dtype=float)
    la = np.log(np.asarray(a, dtype=float))
    mu = -np.polyfit(x, la, 1)[0]
    return 1.0 - math.exp(-mu * L)


def goda_suzuki(t, eta1, eta2, dl, k, omega, t0, t1):
    """Goda & Suzuki (1976): incident and reflected amplitudes of one frequency from two gauges dl apart
    (gauge 2 further from the wave maker; the incident wave travels towards +x).
    eta_j = Re(Z_j e^{i w t}) with Z(x) = a_I e^{-ikx} + a_R e^{+ikx}; solving at x = 0 and x = dl gives
    a_I = (Z1 e^{ik dl} - Z2) / (2 i sin k dl),  a_R = (Z2 - Z1 e^{-ik dl}) / (2 i sin k dl).
    Reliable for 0.05 < dl/L < 0.45 (sin k dl away from 0)."""
    s = math.sin(k * dl)
    if abs(s) < 0.15:
        raise ValueError("gauge spacing dl/L = %.3f too close to a multiple of L/2" % (k * dl / (2 * math.pi)))
    Z = []
    for e in (eta1, eta2):
        tt, ee = _window(t, e, t0, t1)
        M = np.stack([np.ones_like(tt), np.cos(omega * tt), np.sin(omega * tt)], axis=1)
        c, *_ = np.linalg.lstsq(M, ee, rcond=None)
        Z.append(complex(c[1], -c[2]))  # A cos + B sin = Re((A - iB) e^{iwt})
    z1, z2 = Z
    e = complex(math.cos(k * dl), math.sin(k * dl))
    aI = (z1 * e - z2) / (2j * s)
    aR = (z2 - z1 / e) / (2j * s)
    return abs(aI), abs(aR), abs(aR) / abs(aI)


def crest(t, eta):
    """Highest elevation and its time, refined by a parabola through the top sample and its neighbours."""
    t = np.asarray(t, dtype=float)
    eta = np.asarray(eta, dtype=float)
    ok = np.isfinite(eta)
    i = int(np.nanargmax(np.where(ok, eta, -np.inf)))
    if 0 < i < len(t) - 1 and ok[i - 1] and ok[i + 1]:
        y0, y1, y2 = eta[i - 1], eta[i], eta[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            d = 0.5 * (y0 - y2) / den
            h = 0.5 * (t[i + 1] - t[i - 1])
            return float(y1 - 0.25 * (y0 - y2) * d), float(t[i] + d * h)
    return float(eta[i]), float(t[i])


def linear_group(amplitude, f_min, f_max, components, focus_time, focus_x, depth, x, t, g=G):
    """Linear superposition of the focused group at (x, t) (equal amplitudes, as engine/physics/waves.cpp)."""
    n = int(components)
    fs = [f_min + i * (f_max - f_min) / (n - 1) for i in range(n)] if n > 1 else [0.5 * (f_min + f_max)]
    t = np.asarray(t, dtype=float)
    eta = np.zeros_like(t)
    for f in fs:
        om = 2 * math.pi * f
        k = wave_number(om, depth, g)
        eta += amplitude / n * np.cos(k * (x - focus_x) - om * (t - focus_time))
    return eta


# ---------------------------------------------------------------- run reports
def _paddle(case):
    for s in case.get("solids", []):
        m = s.get("motion", {})
        if m.get("kind") in ("piston", "piston_focused"):
            return s, m
    raise ValueError("case has no piston solid")


def _rest_x(solid):
    """The paddle's face: the largest x of its vertices at rest (the fluid is on its +x side)."""
    return max(v[0] for v in solid["vertices"])


def flume_report(run_dir, case=None, periods=(4, 10)):
    if case is None:
        with open(os.path.join(run_dir, "case.resolved.json")) as f:
            case = json.load(f)
    paddle, m = _paddle(case)
    H, T, depth, ramp = m["height"], m["period"], m["depth"], m["ramp"]
    y0 = case["tank"]["min"][1]
    x_face = _rest_x(paddle)
    th = stokes2(H, T, depth)
    k, L, om = th["k"], th["L"], th["omega"]
    t0 = (ramp + periods[0]) * T  # default: periods 5 to 10 after the ramp
    t1 = (ramp + periods[1]) * T
    gz = load_gauges(os.path.join(run_dir, "gauges.csv"))
    t = gz["t"]
    elev = [g for g in case["gauges"] if g["kind"] == "elevation"]
    out = {"H": H, "T": T, "depth": depth, "L": L, "kh": k * depth, "ursell": th["ursell"], "a2_stokes": th["a2"],
           "window": [t0, t1], "gauges": {}}
    if t[-1] < t1 - 0.5 * T:
        raise ValueError("run ends at %.2f s, before the window's end %.2f s" % (t[-1], t1))
    xs, a1s = [], []
    for g in elev:
        x = g["x"] - x_face
        eta = surface_to_elevation(gz[g["name"]], depth, y0)
        c, a, ph, rms = fit_harmonics(t, eta, om, t0, t1)
        # theory: eta = a1 cos(w t - k x) + a2 cos(2 w t - 2 k x): phase_1 = k x, phase_2 = 2 k x
        dphi1 = wrap(ph[0] - k * x)
        dphi2 = wrap(ph[1] - 2 * k * x)
        out["gauges"][g["name"]] = {
            "x": x, "mean": c, "a1": a[0], "a1_err": a[0] / (H / 2) - 1, "a2": a[1], "a2_err": a[1] / th["a2"] - 1,
            "phase_err_T": dphi1 / (2 * math.pi), "phase2_err_T": dphi2 / (4 * math.pi), "rms_residual": rms,
            "still_level": float(np.nanmean(eta[t < 0.5])) if np.any(t < 0.5) else float("nan")}
        if g["name"].startswith("eta_") and g["name"].endswith("L"):
            xs.append(x)
            a1s.append(a[0])
    if len(xs) >= 2:
        out["decay_per_L"] = decay_per_wavelength(xs, a1s, L)
    pcol = paddle["name"] + "_x"
    if pcol in gz:
        # the paddle as the engine moved it, against the piston law (reference point = rest centroid + X(t))
        x0 = gz[pcol][0]
        w = (t >= t0) & (t <= t1)
        out["second_order"] = m.get("second_order", "full")
        want = piston_law(H, T, depth, t[w], ramp, out["second_order"])
        out["paddle_motion_err"] = float(np.max(np.abs(gz[pcol][w] - x0 - want)))
        out["paddle_stroke"] = float(np.ptp(gz[pcol][w]))
    pair = [g for g in elev if g["name"] in ("refl_a", "refl_b")]
    if len(pair) == 2:
        ga, gb = sorted(pair, key=lambda g: g["x"])
        aI, aR, kr = goda_suzuki(t, surface_to_elevation(gz[ga["name"]], depth, y0),
                                 surface_to_elevation(gz[gb["name"]], depth, y0), gb["x"] - ga["x"], k, om, t0, t1)
        out["reflection"] = {"a_incident": aI, "a_reflected": aR, "Kr": kr, "dl_over_L": (gb["x"] - ga["x"]) / L}
    summ = os.path.join(run_dir, "summary.json")
    if os.path.exists(summ):
        with open(summ) as f:
            s = json.load(f)
        out["summary"] = {key: s.get(key) for key in ("status", "steps", "n_fluid", "n_wall", "n_solid_ghosts",
                                                      "wall_time_s", "ranks", "core_us_per_particle_step",
                                                      "lost_particles", "wall_reflections", "solid_crossings")}
        # cost from the ranks' CPU time (the wall-clock figure counts the waits of a shared machine)
        cpu = sum(r.get("sph_cpu", 0.0) for r in s.get("per_rank", []))
        if s.get("n_fluid") and s.get("steps"):
            out["summary"]["cpu_s"] = cpu
            out["summary"]["cpu_us_per_particle_step"] = cpu / (s["n_fluid"] * s["steps"]) * 1e6
    return out


def flume_accept(rep, target):
    """Which acceptance figures pass: a dict name -> (value, limit, ok)."""
    res = {}
    g = [v for n, v in rep["gauges"].items() if n.startswith("eta_")]
    res["a1_err"] = (max(abs(v["a1_err"]) for v in g), target["first_harmonic"], None)
    res["a2_err"] = (max(abs(v["a2_err"]) for v in g), target["second_harmonic"], None)
    res["phase_T"] = (max(abs(v["phase_err_T"]) for v in g), target["phase_T"], None)
    if "decay_per_L" in rep:
        res["decay_per_L"] = (rep["decay_per_L"], target["decay_per_wavelength"], None)
    if "reflection" in rep:
        res["Kr"] = (rep["reflection"]["Kr"], target["reflection"], None)
    return {n: (v, lim, v <= lim) for n, (v, lim, _) in res.items()}


def focused_report(run_dir, case=None, gauge=None):
    if case is None:
        with open(os.path.join(run_dir, "case.resolved.json")) as f:
            case = json.load(f)
    paddle, m = _paddle(case)
    depth = m["depth"]
    y0 = case["tank"]["min"][1]
    x_face = _rest_x(paddle)
    gz = load_gauges(os.path.join(run_dir, "gauges.csv"))
    t = gz["t"]
    elev = [g for g in case["gauges"] if g["kind"] == "elevation"]
    g = next(gg for gg in elev if gg["name"] == gauge) if gauge else min(
        elev, key=lambda gg: abs(gg["x"] - x_face - m["focus_x"]))
    x = g["x"] - x_face
    eta = surface_to_elevation(gz[g["name"]], depth, y0)
    lin = linear_group(m["amplitude"], m["f_min"], m["f_max"], m["components"], m["focus_time"], m["focus_x"], depth,
                       x, t)
    cl, tl = crest(t, lin)
    # the measured crest of the incident group: within 1.5 centre periods of the linear crest's time (a
    # reflection from a plate or the sponge comes later)
    near = np.abs(t - tl) <= 3.0 / (m["f_min"] + m["f_max"])
    c, tc = crest(t[near], eta[near])
    # trough depth and the crest-trough asymmetry: the second-order bound waves raise crests and flatten troughs
    tr = float(-np.nanmin(eta[np.abs(t - tl) < 3.0])) if np.any(np.abs(t - tl) < 3.0) else float("nan")
    out = {"gauge": g["name"], "x": x, "crest": c, "crest_time": tc, "linear_crest": cl, "linear_time": tl,
           "crest_ratio": c / cl, "time_err": tc - tl, "trough": tr,
           "still_level": float(np.nanmean(eta[t < 0.3])) if np.any(t < 0.3) else float("nan")}
    for col in gz:
        if col.endswith("_fx"):
            fx = gz[col]
            out[col + "_max"] = float(np.nanmax(fx))
            out[col + "_min"] = float(np.nanmin(fx))
            # The wave load: the running mean over 50 ms, a twentieth of the group's shortest period (it keeps
            # 99.6 % of a 1 Hz component), without the spikes of single particles pushed at a corner (the
            # contact layer's reactions last a few steps; the gauges sample them).
            n = max(1, int(round(0.05 / float(np.median(np.diff(t)))))) if len(t) > 1 else 1
            smooth = np.convolve(fx, np.ones(n) / n, "valid")
            out[col + "_max_50ms"] = float(np.nanmax(smooth))
            out[col + "_min_50ms"] = float(np.nanmin(smooth))
            out[col + "_rms"] = float(np.sqrt(np.nanmean(fx ** 2)))
    return out


# ---------------------------------------------------------------- self-tests on synthetic signals
# ---------------------------------------------------------------- along the flume, from snapshots
def snapshot_profile(run_dir, t0, t1, xs=None, case=None):
    """The flume along its length from the run's snapshots (output.snapshot_interval small, e.g. 0.04 s):
    the surface height at each x (the gauge's rule: top fluid particle within dx, plus dx/2), fitted over
    [t0, t1]; the first harmonic a1(x), the second harmonic's complex amplitude split by least squares
    into the bound wave (wavenumber 2k) and a free one (the linear k at 2 omega), the log-linear decay of
    a1 over 1-14 m, and the RMS bulk vorticity (velocities binned on 0.15 m cells, y < 0.6 m, 1-14 m,
    central differences: irrotational waves have none; against the wave's k a omega). Needs h5py."""
    import glob
    import h5py
    if case is None:
        with open(os.path.join(run_dir, "case.resolved.json")) as f:
            case = json.load(f)
    paddle, m = _paddle(case)
    H, T, depth = m["height"], m["period"], m["depth"]
    dx = case["particle_spacing"]
    x_face = _rest_x(paddle)
    th = stokes2(H, T, depth)
    k, om = th["k"], th["omega"]
    kf = wave_number(2 * om, depth)
    xs = np.arange(0.5, 15.0, 0.25) if xs is None else np.asarray(xs, dtype=float)
    cell, ts, top, vort = 0.15, [], [], []
    nx, ny = int(15.0 / cell), int(0.6 / cell)
    for f in sorted(glob.glob(os.path.join(run_dir, "particles_*.h5"))):
        with h5py.File(f, "r") as h:
            t = float(h.attrs["time"])
            if t < t0 - 1e-9 or t > t1 + 1e-9:
                continue
            p = h["position"][:]
            u = h["velocity"][:]
        px = p[:, 0] - x_face
        ts.append(t)
        top.append([p[np.abs(px - x) < dx, 1].max() + dx / 2 for x in xs])
        ix, iy = np.floor(px / cell).astype(int), np.floor(p[:, 1] / cell).astype(int)
        sel = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        cnt, U, V = np.zeros((nx, ny)), np.zeros((nx, ny)), np.zeros((nx, ny))
        np.add.at(cnt, (ix[sel], iy[sel]), 1)
        np.add.at(U, (ix[sel], iy[sel]), u[sel, 0])
        np.add.at(V, (ix[sel], iy[sel]), u[sel, 1])
        ok = cnt > 0
        U[ok] /= cnt[ok]
        V[ok] /= cnt[ok]
        w = (V[2:, 1:-1] - V[:-2, 1:-1]) / (2 * cell) - (U[1:-1, 2:] - U[1:-1, :-2]) / (2 * cell)
        good = ok[2:, 1:-1] & ok[:-2, 1:-1] & ok[1:-1, 2:] & ok[1:-1, :-2]
        xc = (np.arange(1, nx - 1) + 0.5) * cell
        good &= ((xc > 1.0) & (xc < 14.0))[:, None]
        vort.append(float(np.sqrt(np.mean(w[good] ** 2))))
    if len(ts) < 8:
        raise ValueError("fewer than 8 snapshots in [%g, %g]" % (t0, t1))
    ts, top = np.array(ts), np.array(top)
    a1, c2 = [], []
    for j in range(len(xs)):
        _, a, ph, _ = fit_harmonics(ts, top[:, j] - (case["tank"]["min"][1] + depth), om, t0, t1)
        a1.append(a[0])
        c2.append(a[1] * np.exp(1j * ph[1]))
    a1, c2 = np.array(a1), np.array(c2)
    L = 2 * math.pi / k
    sel = (xs >= 1.0) & (xs <= 14.0)
    slope, icpt = np.polyfit(xs[sel] / L, np.log(a1[sel]), 1)
    split = {}
    for lo, hi in ((1.0, 8.0), (6.0, 14.0)):
        mm = (xs >= lo) & (xs <= hi)
        M = np.stack([np.exp(2j * k * xs[mm]), np.exp(1j * kf * xs[mm])], 1)
        sol = np.linalg.lstsq(M, c2[mm], rcond=None)[0]
        split["%g-%g m" % (lo, hi)] = {"bound": float(abs(sol[0])), "bound_err": float(abs(sol[0]) / th["a2"] - 1),
                                        "free": float(abs(sol[1]))}
    return {"x": xs.tolist(), "a1_err": (a1 / (H / 2) - 1).tolist(), "a2": np.abs(c2).tolist(),
            "a1_at_paddle_err": float(math.exp(icpt) / (H / 2) - 1), "decay_per_L": float(1 - math.exp(slope)),
            "second_harmonic": split, "a2_stokes": th["a2"], "bulk_vorticity_rms": float(np.mean(vort)),
            "wave_vorticity_scale": k * (H / 2) * om, "window": [t0, t1]}



def selftest():
    rng = np.random.default_rng(7)
    fails = []

    def check(name, got, want, tol):
        ok = abs(got - want) <= tol
        print("%-40s got %.6g want %.6g tol %.2g %s" % (name, got, want, tol, "ok" if ok else "FAIL"))
        if not ok:
            fails.append(name)

    H, T, d = 0.1, 2.0, 0.7
    th = stokes2(H, T, d)
    k, om, L = th["k"], th["omega"], th["L"]
    check("L for T=2 s, d=0.7 m", L, 4.623645579, 1e-8)
    check("Stokes-2 bound amplitude", th["a2"], 0.0051317965, 1e-9)
    t = np.arange(0, 30, 0.01)
    # harmonics: a known Stokes-2 wave with noise (the gauge's quantisation: +-dx/2 uniform, dx = 0.02)
    x = 2 * L
    eta = 0.05 * np.cos(om * t - k * x) + th["a2"] * np.cos(2 * (om * t - k * x)) + 0.003
    noisy = eta + rng.uniform(-0.01, 0.01, t.size)
    c, a, ph, _ = fit_harmonics(t, noisy, om, 12, 24)
    check("first harmonic from noisy signal", a[0], 0.05, 0.0005)
    check("second harmonic from noisy signal", a[1], th["a2"], 0.0005)
    check("phase (T) from noisy signal", wrap(ph[0] - k * x) / (2 * math.pi), 0.0, 0.002)
    check("mean level", c, 0.003, 3e-4)
    # decay: 3% per wavelength
    xs = np.array([1, 2, 3]) * L
    check("decay per wavelength", decay_per_wavelength(xs, 0.05 * 0.97 ** (xs / L), L), 0.03, 1e-12)
    # Goda-Suzuki: incident 0.05, reflected Kr = 0.04, 0.2 and 0 with arbitrary phases, gauges 0.17-0.3 L apart,
    # a bound second harmonic and a little noise: Kr back within 1% (relative; 0.001 absolute for Kr = 0)
    for kr_true, dl, phase in ((0.04, 0.25 * L, 0.7), (0.2, 0.17 * L, -2.1), (0.05, 0.3 * L, 2.9), (0.0, 0.3 * L, 0.0)):
        x1 = 2.2 * L
        e1 = 0.05 * np.cos(om * t - k * x1) + 0.05 * kr_true * np.cos(om * t + k * x1 + phase)
        e2 = 0.05 * np.cos(om * t - k * (x1 + dl)) + 0.05 * kr_true * np.cos(om * t + k * (x1 + dl) + phase)
        e1 = e1 + th["a2"] * np.cos(2 * (om * t - k * x1)) + rng.normal(0, 2e-4, t.size)
        e2 = e2 + th["a2"] * np.cos(2 * (om * t - k * (x1 + dl))) + rng.normal(0, 2e-4, t.size)
        aI, aR, kr = goda_suzuki(t, e1, e2, dl, k, om, 12, 24)
        check("Goda-Suzuki Kr=%.2f dl/L=%.2f" % (kr_true, dl / L), kr, kr_true, 0.01 * kr_true if kr_true > 0 else 1e-3)
        check("Goda-Suzuki incident amplitude", aI, 0.05, 0.0005)
    # a reflection that goes the other way must not be read as incident (sign convention)
    e1 = 0.05 * np.cos(om * t + k * 0)
    e2 = 0.05 * np.cos(om * t + k * (0.25 * L))
    aI, aR, kr = goda_suzuki(t, e1, e2, 0.25 * L, k, om, 12, 24)
    check("pure reflected wave: incident amplitude", aI, 0.0, 1e-9)
    # crest and time of a focused group at the focus (linear superposition is its own reference)
    tt = np.arange(0, 40, 0.02)
    lin = linear_group(0.1, 0.4, 1.0, 32, 20.013, 8.0, 0.7, 8.0, tt)
    cc, tc = crest(tt, lin)
    check("group crest at the focus", cc, 0.1, 2e-4)
    check("group crest time", tc, 20.013, 2e-3)
    if fails:
        print("FAILED:", ", ".join(fails))
        return 1
    print("all self-tests passed")
    return 0


def plot_flume(run_dir, png):
    """Elevation at the three gauges against Stokes-2 over the analysis window."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(os.path.join(run_dir, "case.resolved.json")) as f:
        case = json.load(f)
    paddle, m = _paddle(case)
    gz = load_gauges(os.path.join(run_dir, "gauges.csv"))
    t = gz["t"]
    th = stokes2(m["height"], m["period"], m["depth"])
    names = [g for g in case["gauges"] if g["kind"] == "elevation" and g["name"].startswith("eta_")]
    fig, axs = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names)), sharex=True)
    for ax, g in zip(np.atleast_1d(axs), names):
        x = g["x"] - _rest_x(paddle)
        ax.plot(t, surface_to_elevation(gz[g["name"]], m["depth"], case["tank"]["min"][1]), lw=0.8, label="SPH")
        tt = t[t >= 0]
        theory = 0.5 * m["height"] * np.cos(th["omega"] * tt - th["k"] * x) + th["a2"] * np.cos(
            2 * (th["omega"] * tt - th["k"] * x))
        ax.plot(tt, np.where(tt > x / th["cg"] + m["ramp"] * m["period"], theory, np.nan), "k--", lw=0.7,
                label="Stokes-2")
        ax.axvspan((m["ramp"] + 4) * m["period"], (m["ramp"] + 10) * m["period"], color="0.9")
        ax.set_ylabel(g["name"] + " (m)")
    np.atleast_1d(axs)[0].legend(loc="upper left", fontsize=8)
    np.atleast_1d(axs)[-1].set_xlabel("t (s)")
    fig.suptitle("stokes_flume_2d, dx = %g m: elevation at 1, 2, 3 L (grey: the analysis window)" %
                 case["particle_spacing"], fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def plot_focused(noplate_dir, plate_dir, png):
    """The group at the focus without the plate against linear superposition; with it, the elevation in front
    of the plate and the plate's horizontal load."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for run, gname, ax, title in ((noplate_dir, "eta_focus", axs[0], "no plate, at the focus"),
                                  (plate_dir, "eta_26885", axs[1], "plate, 15 mm in front of it")):
        if not run or not os.path.exists(os.path.join(run, "gauges.csv")):
            continue
        with open(os.path.join(run, "case.resolved.json")) as f:
            case = json.load(f)
        paddle, m = _paddle(case)
        gz = load_gauges(os.path.join(run, "gauges.csv"))
        t = gz["t"]
        x = next(g["x"] for g in case["gauges"] if g["name"] == gname) - _rest_x(paddle)
        ax.plot(t, surface_to_elevation(gz[gname], m["depth"], case["tank"]["min"][1]), lw=0.8, label="SPH")
        ax.plot(t, linear_group(m["amplitude"], m["f_min"], m["f_max"], m["components"], m["focus_time"],
                                m["focus_x"], m["depth"], x, t), "k--", lw=0.7, label="linear, no plate")
        ax.set_ylabel("eta (m)")
        ax.set_title(title, fontsize=9)
        ax.legend(loc="upper left", fontsize=8)
        if run == plate_dir and "plate_fx" in gz:
            axs[2].plot(t, gz["plate_fx"], lw=0.8)
            axs[2].set_ylabel("plate_fx (N/m)")
            axs[2].set_title("horizontal load on the plate (fluid on the plate, +x downstream)", fontsize=9)
    axs[2].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def main(argv):
    if len(argv) >= 2 and argv[1] == "selftest":
        return selftest()
    if len(argv) == 4 and argv[1] == "plot-flume":
        plot_flume(argv[2], argv[3])
        return 0
    if len(argv) == 5 and argv[1] == "plot-focused":
        plot_focused(argv[2], argv[3], argv[4])
        return 0
    if len(argv) == 5 and argv[1] == "profile":
        print(json.dumps(snapshot_profile(argv[2], float(argv[3]), float(argv[4])), indent=1))
        return 0
    if len(argv) >= 3 and argv[1] in ("flume", "focused"):
        case = None
        if len(argv) >= 4:
            with open(argv[3]) as f:
                case = json.load(f)
        rep = flume_report(argv[2], case) if argv[1] == "flume" else focused_report(
            argv[2], case, argv[4] if len(argv) >= 5 else None)
        print(json.dumps(rep, indent=1))
        return 0
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
