#!/usr/bin/env python3
"""Table 1 report: reads the runs written by table1.sh, prints the table, writes table1.json and
the figures (matplotlib, Debian's python3-matplotlib)."""
import json, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

out = sys.argv[1]
names = ["static", "a", "b", "c", "d"]
rows = {}
for n in names:
    s = json.load(open(f"{out}/{n}/summary.json"))
    tel = [json.loads(l) for l in open(f"{out}/{n}/telemetry.ndjson")]
    cpu = np.array([[r["sph_cpu"] for r in t["ranks"]] for t in tel])
    ncn = np.array([[r["n_fluid"] + r["n_wall"] + r["n_interp"] + r["n_halo"] for r in t["ranks"]] for t in tel])
    def emax(a):
        m = a.mean(axis=1)
        e = (a.max(axis=1) - a.min(axis=1)) / np.where(m > 0, m, 1)
        return float(e[len(e) // 10:].mean())
    lb = s["load_balance"]
    rows[n] = {"wall_time_s": float(open(f"{out}/{n}.wall").read().split()[-1]),
               "critical_path_s": lb["critical_path_s"], "e_max_sph_cpu_mean": emax(cpu),
               "e_max_particles_mean": emax(ncn), "check_time_share": lb["check_time_share"],
               "steps": s["steps"], "sim_time": s["sim_time"]}
    rows[n]["_tel"] = tel
print(f"{'test':8} {'critical path s':>16} {'E_max cpu':>10} {'E_max N_cn':>11} {'check share':>12} {'wall s':>8}")
for n in names:
    r = rows[n]
    print(f"{n:8} {r['critical_path_s']:16.1f} {r['e_max_sph_cpu_mean']:10.3f} {r['e_max_particles_mean']:11.3f} "
          f"{r['check_time_share']:12.4f} {r['wall_time_s']:8.1f}")
b, d, st = rows["b"]["critical_path_s"], rows["d"]["critical_path_s"], rows["static"]["critical_path_s"]
print(f"(d) vs (b) critical path: {100 * (b - d) / b:+.1f} % (the paper: (d) 15.2 % faster than (b))")
for n in "abcd":
    print(f"({n}) vs static critical path: {100 * (st - rows[n]['critical_path_s']) / st:+.1f} %")
json.dump({n: {k: v for k, v in r.items() if not k.startswith('_')} for n, r in rows.items()},
          open(f"{out}/table1.json", "w"), indent=2)

tel = rows["d"]["_tel"]
t = np.array([x["t"] for x in tel])
cpu = np.array([[r["sph_cpu"] for r in x["ranks"]] for x in tel])
fig, ax = plt.subplots(figsize=(8, 3.5))
bins = min(400, len(t))
idx = np.array_split(np.arange(len(t)), bins)
hm = np.array([cpu[i].mean(axis=0) for i in idx]).T * 1e3
im = ax.imshow(hm, aspect="auto", origin="lower", extent=[t[0], t[-1], -0.5, hm.shape[0] - 0.5], cmap="viridis")
ax.set_xlabel("t (s)"); ax.set_ylabel("rank"); ax.set_title("SPH CPU time per step, test (d) (cf. seed Fig. 12)")
fig.colorbar(im, label="ms"); fig.tight_layout(); fig.savefig(f"{out}/fig12_heatmap_sph_time.png", dpi=110)

fig, axs = plt.subplots(1, 4, figsize=(14, 3.2), sharey=True)
for ax, n in zip(axs, "abcd"):
    tl = rows[n]["_tel"]
    tt = [x["t"] for x in tl]
    ncn = np.array([[r["n_fluid"] + r["n_wall"] + r["n_interp"] + r["n_halo"] for r in x["ranks"]] for x in tl])
    ax.plot(tt, ncn, lw=0.7); ax.set_title(f"test ({n})"); ax.set_xlabel("t (s)")
axs[0].set_ylabel("N_cn per rank")
fig.suptitle("calculation particles per rank (cf. seed Fig. 8)"); fig.tight_layout()
fig.savefig(f"{out}/fig8_particles_per_rank.png", dpi=110)

fig, axs = plt.subplots(1, 3, figsize=(14, 3.4))
for ax, frac in zip(axs, [0.0, 0.5, 1.0]):
    x = tel[min(len(tel) - 1, int(frac * (len(tel) - 1)))]
    for r in x["ranks"]:
        lo, hi = r["bounds"]["min"], r["bounds"]["max"]
        ax.add_patch(plt.Rectangle(lo, hi[0] - lo[0], hi[1] - lo[1], alpha=0.35, color=plt.cm.tab20(r["rank"] % 20)))
        ax.text((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, f"{r['rank']}\n{r['n_fluid']}", ha="center", va="center", fontsize=7)
    ax.set_xlim(-0.2, 5.6); ax.set_ylim(-0.2, 3.2); ax.set_aspect("equal"); ax.set_title(f"test (d), t = {x['t']:.2f} s")
fig.suptitle("subdomains (rank, fluid particles) (cf. seed Fig. 7)"); fig.tight_layout()
fig.savefig(f"{out}/fig7_layout.png", dpi=110)
print(f"figures in {out}")
