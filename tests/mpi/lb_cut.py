"""Checks the initial balance's direct cut (load_balance.initial): the particle profiles, summed over
the ranks, place the boundaries in one reshuffle, so that the iterations after it start balanced
to within the tolerance and stop at once (one-spacing moves took 20-34 iterations for the 3D
grids below, and 172 for the 2D split, and ended less balanced).
   lb_cut.py SUMMARY MAX_ITERATIONS MAX_E"""
import json
import sys

s = json.load(open(sys.argv[1]))
lb = s["load_balance"]
max_it, max_e = int(sys.argv[2]), float(sys.argv[3])
fluid = [r["n_fluid"] for r in s["per_rank"]]
print(f"initial iterations {lb['initial_iterations']} (at most {max_it}), initial E_max "
      f"{lb['initial_e_max']:.4f} (below {max_e}), fluid per rank {fluid}")
ok = lb["initial_iterations"] <= max_it and lb["initial_e_max"] < max_e and min(fluid) > 0
sys.exit(0 if ok else 1)
