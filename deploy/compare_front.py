#!/usr/bin/env python3
"""Compare a run's front gauge with Martin & Moyce (1952), n^2 = 2 (shared/reference).

The same metric as tests/validation/metrics.py (front_rms_H, front_lead_H): the distance the
surge front has run from the column's toe, d/H, against t sqrt(g/H), H the column height (the
front is driven by H; its speed tends to 2 sqrt(gH)). For the seed's 2H x H column (n^2 = 1/2)
this compares a wider column with the experiment's tall one, so part of the difference is the
scene. Standard library only.
    compare_front.py RUN_DIR REFERENCE_CSV
"""
import csv, json, math, sys

run, ref_file = sys.argv[1], sys.argv[2]
case = json.load(open(f"{run}/summary.json"))["resolved_case"]
block = case["fluid_blocks"][0]
H = block["max"][1] - block["min"][1]
g = math.sqrt(sum(c * c for c in case["gravity"]))
rows = list(csv.DictReader(open(f"{run}/gauges.csv")))
ts = [float(r["t"]) * math.sqrt(g / H) for r in rows]
d = [(float(r["front"]) - block["max"][0]) / H for r in rows]
to_wall = (case["tank"]["max"][0] - block["max"][0]) / H
ref = list(csv.DictReader(line for line in open(ref_file) if not line.startswith("#")))


def at(t):
    for i in range(1, len(ts)):
        if ts[i] >= t:
            return d[i - 1] + (d[i] - d[i - 1]) * (t - ts[i - 1]) / (ts[i] - ts[i - 1])
    return None


print("front against Martin & Moyce (1952), n^2 = 2: distance run from the toe d/H against t sqrt(g/H)")
print("  t√(g/H)  d/H (M&M)  d/H (run)   diff")
err = []
for r in ref:
    t, dm = float(r["t_sqrt_g_over_H"]), float(r["x_over_H"]) - 0.5  # n^2 = 2: the toe starts at H/2
    dr = at(t)
    if dr is None or dr > to_wall - 0.05:
        break
    err.append(dr - dm)
    print(f"  {t:7.3f}  {dm:9.3f}  {dr:9.3f}  {dr - dm:+6.3f}")
if err:
    rms = math.sqrt(sum(e * e for e in err) / len(err))
    print(f"  RMS {rms:.3f} H, mean lead {sum(err) / len(err):+.3f} H over {len(err)} points "
          "(no gate is modelled: gate-less codes lead the experiment)")
