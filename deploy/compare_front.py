#!/usr/bin/env python3
"""Compare a run's front gauge with Martin & Moyce (1952), n^2 = 2 (shared/reference).

M&M scale the surge front as Z = x/a against T = n t sqrt(g/a), with a the column's base width
and n^2 its height over width; in that scaling columns of different n nearly collapse onto one
curve, which is how a column of another aspect ratio (the seed's 2H x H, n^2 = 1/2) is compared.
Standard library only.
    compare_front.py RUN_DIR REFERENCE_CSV
"""
import csv, json, math, sys

run, ref_file = sys.argv[1], sys.argv[2]
case = json.load(open(f"{run}/summary.json"))["resolved_case"]
block = case["fluid_blocks"][0]
a = block["max"][0] - block["min"][0]
height = block["max"][1] - block["min"][1]
n = math.sqrt(height / a)
g = math.sqrt(sum(c * c for c in case["gravity"]))
rows = list(csv.DictReader(open(f"{run}/gauges.csv")))
T = [n * float(r["t"]) * math.sqrt(g / a) for r in rows]
Z = [(float(r["front"]) - block["min"][0]) / a for r in rows]
# the comparison ends where the run's front reaches the opposite wall
wall_Z = (case["tank"]["max"][0] - block["min"][0]) / a
ref = list(csv.DictReader(line for line in open(ref_file) if not line.startswith("#")))

def at(t):
    for i in range(1, len(T)):
        if T[i] >= t:
            return Z[i - 1] + (Z[i] - Z[i - 1]) * (t - T[i - 1]) / (T[i] - T[i - 1])
    return None

print(f"front against Martin & Moyce (1952), n^2 = 2 (this column: n^2 = {n*n:.2f}), Z = x/a vs T = n t sqrt(g/a):")
print("      T    Z(M&M)  Z(run)   diff")
err = []
for r in ref:
    t, z = float(r["T_mm"]), float(r["Z_mm"])
    zr = at(t)
    if zr is None or zr > wall_Z - 0.05:
        break
    err.append(zr - z)
    print(f"  {t:5.2f}  {z:6.2f}  {zr:6.2f}  {zr - z:+6.2f}")
if err:
    rms = math.sqrt(sum(e * e for e in err) / len(err))
    print(f"  RMS {rms:.3f} a, mean {sum(err)/len(err):+.3f} a over {len(err)} points "
          "(no gate is modelled: gate-less codes lead the experiment)")
