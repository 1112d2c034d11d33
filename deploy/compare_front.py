#!/usr/bin/python3
"""Compare a run's front gauge with Martin & Moyce (1952), n^2 = 2 (../shared/reference), in the
study's metric, which tests/validation/metrics.py defines once (front_comparison, front_metrics;
the service's /accuracy computes the same): the distance the surge front has run from the
column's toe, d/H, against t sqrt(g/H), H the column height. For the seed's 2H x H column
(n^2 = 1/2) this compares a wider column with the experiment's tall one, so part of the
difference is the scene. Needs Debian's python3-numpy.
    compare_front.py RUN_DIR
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "validation"))
import metrics  # noqa: E402

summary, gauges = metrics.read_run(sys.argv[1])
case = summary["resolved_case"]
rows = metrics.front_comparison(case, gauges)
print("front against Martin & Moyce (1952), n^2 = 2: distance run from the toe d/H against t √(g/H)")
print("  t√(g/H)  d/H (M&M)  d/H (run)   diff")
for t, d, dr in rows:
    print(f"  {t:7.3f}  {d:9.3f}  {dr:9.3f}  {dr - d:+6.3f}")
m = metrics.front_metrics(case, gauges)
if m:
    print(f"  RMS {m['front_rms_H']:.3f} H, mean lead {m['front_lead_H']:+.3f} H over {m['front_points']} points "
          "(without a gate the front leads the experiment)")
