#!/usr/bin/env bash
# Benchmark (not a test): the load balancer on the Stokes flume, where the wave travels away from
# the paddle into water at rest (seed Fig. 17: the SPH time per rank along the run). The shipped
# stokes_flume_2d on NP ranks in a row along the flume (grid [NP, 1]), once static and once with
# the balancer (cpu_time, initial balance, e_d = 0.05 as the seed's §5.2, a check every 10 steps);
# cpu_time stands in for running time when the ranks share cores. Writes the Fig. 17 heat maps of
# both runs, the particles per rank, and flume_balance.json (E_max, critical paths) into OUT.
#   tests/bench/flume_balance.sh [OUT] [extra --set ...]
# Defaults: NP=4, Δx = 0.07 m (d/Δx = 10, 2,800 fluid particles), the whole 24 s.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
out=${1:-$here/build/flume_balance}
shift || true
np=${NP:-4}
build=${BUILD:-$here/build}
mkdir -p "$out"
flags=(--oversubscribe)
[ "$(id -u)" -eq 0 ] && flags+=(--allow-run-as-root)
common=(run "$here/engine/cases/stokes_flume_2d.json" --quiet --set particle_spacing="${DX:-0.07}"
        --set "decomposition.grid=[$np,1]" --set output.snapshot_interval=0 --set output.gauge_interval=0.05
        --set telemetry.interval=1 "$@")
run() {  # name measure initial
  echo "flume on $np ranks: $1 (measure $2, initial balance $3)"
  /usr/bin/time -f "%e" -o "$out/$1.wall" mpirun "${flags[@]}" -np "$np" "$build/bin/sph-engine" "${common[@]}" \
    --set load_balance.measure="$2" --set load_balance.initial="$3" --set load_balance.tolerance=0.05 \
    --set load_balance.interval=10 --out "$out/$1"
}
run static none false
run balanced cpu_time true
/usr/bin/python3 - "$out" <<'PY'
import json, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

out = sys.argv[1]
res, tels = {}, {}
for n in ("static", "balanced"):
    s = json.load(open(f"{out}/{n}/summary.json"))
    tel = [json.loads(l) for l in open(f"{out}/{n}/telemetry.ndjson")]
    cpu = np.array([[r["sph_cpu"] for r in t["ranks"]] for t in tel])
    m = cpu.mean(axis=1)
    e = (cpu.max(axis=1) - cpu.min(axis=1)) / np.where(m > 0, m, 1)
    lb = s["load_balance"]
    res[n] = {"wall_time_s": float(open(f"{out}/{n}.wall").read().split()[-1]),
              "critical_path_s": lb["critical_path_s"], "sph_cpu_max_sum_s": float(cpu.max(axis=1).sum()),
              "sph_cpu_mean_sum_s": float(m.sum()), "e_max_sph_cpu_mean": float(e[len(e) // 10:].mean()),
              "e_max_mean_engine": lb.get("e_max_mean"), "checks": lb.get("checks"),
              "steps": s["steps"], "sim_time": s["sim_time"], "lost_particles": s.get("lost_particles"),
              "solid_crossings": s.get("solid_crossings"), "wall_reflections": s.get("wall_reflections")}
    tels[n] = (np.array([t["t"] for t in tel]), cpu,
               np.array([[r["n_fluid"] for r in t["ranks"]] for t in tel]))
st, ba = res["static"], res["balanced"]
res["critical_path_gain"] = (st["critical_path_s"] - ba["critical_path_s"]) / st["critical_path_s"]
json.dump(res, open(f"{out}/flume_balance.json", "w"), indent=2)
for n in ("static", "balanced"):
    r = res[n]
    print(f"{n:9} critical path {r['critical_path_s']:8.1f} s  sum of max SPH CPU {r['sph_cpu_max_sum_s']:8.1f} s  "
          f"E_max {r['e_max_sph_cpu_mean']:.3f}  wall {r['wall_time_s']:.0f} s  steps {r['steps']}  "
          f"lost {r['lost_particles']} crossings {r['solid_crossings']} reflections {r['wall_reflections']}")
print(f"balanced vs static critical path: {100 * res['critical_path_gain']:+.1f} %")

fig, axs = plt.subplots(3, 1, figsize=(9, 8.5))
vmax = max(np.percentile(tels[n][1], 99) for n in tels) * 1e3
for ax, n in zip(axs[:2], ("static", "balanced")):
    t, cpu, _ = tels[n]
    idx = np.array_split(np.arange(len(t)), min(300, len(t)))
    hm = np.array([cpu[i].mean(axis=0) for i in idx]).T * 1e3
    im = ax.imshow(hm, aspect="auto", origin="lower", extent=[t[0], t[-1], -0.5, hm.shape[0] - 0.5],
                   cmap="viridis", vmin=0, vmax=vmax)
    ax.set_ylabel("rank (paddle at 0)")
    ax.set_title(f"SPH CPU time per step, {n} (cf. seed Fig. 17); critical path {res[n]['critical_path_s']:.0f} s, "
                 f"E_max {res[n]['e_max_sph_cpu_mean']:.2f}", fontsize=9)
    fig.colorbar(im, ax=ax, label="ms")
t, _, nf = tels["balanced"]
axs[2].plot(t, nf, lw=0.8)
axs[2].set_xlabel("t (s)"); axs[2].set_ylabel("fluid particles per rank, balanced")
fig.tight_layout()
fig.savefig(f"{out}/fig17_flume_heatmap.png", dpi=110)
PY
