"""Checks the ranks' SPH CPU time where they share cores (more ranks than cores): their sum is
about the 1-rank run's (the same work, plus the halos), and no rank that holds fluid reads 0. With
the communication layer's wall time taken for its CPU time, a rank that yielded its core while it
waited came out at 0 (4 ranks on 2 cores: 0.000-0.003 s each).   sph_cpu.py ONE_RANK MANY_RANKS"""
import json
import os
import sys

one, many = (json.load(open(p)) for p in sys.argv[1:3])
t1 = one["per_rank"][0]["sph_cpu"]
ranks = many["per_rank"]
total = sum(r["sph_cpu"] for r in ranks)
print(f"1 rank: {t1:.3f} s; {len(ranks)} ranks: " + ", ".join(f"{r['sph_cpu']:.3f}" for r in ranks)
      + f" s, sum {total:.3f} s ({total / t1:.2f} of 1 rank); cores_shared {many['cores_shared']}, "
      f"{os.cpu_count()} CPUs here")
ok = 0.7 * t1 <= total <= 2.0 * t1
# a rank's SPH CPU time at least a fifth of its fluid share of the 1-rank time
ok = ok and all(r["sph_cpu"] >= 0.2 * t1 * r["n_fluid"] / one["n_fluid"] for r in ranks)
if len(os.sched_getaffinity(0)) < len(ranks):
    ok = ok and many["cores_shared"] is True
ok = ok and one["cores_shared"] is False
sys.exit(0 if ok else 1)
