"""Checks summary.json's per-rank comm_phases: the phases a step goes through, none negative,
adding up to the rank's comm_time; and that the step's reduction hid the next step's start on
most steps that kept their lists (Solver::begin_next_step).   comm_phases.py SUMMARY NP"""
import json
import sys

summary = json.load(open(sys.argv[1]))
ranks = summary["per_rank"]
want = {"migrate", "halo", "refresh_state", "refresh_gradient", "reduce"}
ok = len(ranks) == int(sys.argv[2])
for r in ranks:
    p = r["comm_phases"]
    total = sum(p.values())
    print(f"rank {r['rank']}: comm_time {r['comm_time']:.4f} s, phases {total:.4f} s {p}")
    ok = ok and set(p) == want and min(p.values()) >= 0
    ok = ok and abs(total - r["comm_time"]) <= 1e-3 + 0.01 * r["comm_time"]
    ok = ok and p["refresh_state"] > 0 and p["refresh_gradient"] > 0 and p["halo"] > 0
early, dropped = summary["steps_begun_early"], summary["early_starts_dropped"]
kept = summary["steps"] - summary["neighbour_list_builds"]
print(f"{summary['steps']} steps, {kept} kept their lists, {early} begun early, {dropped} early starts dropped")
ok = ok and 0.5 * kept < early <= kept and 0 <= dropped <= 0.1 * early
sys.exit(0 if ok else 1)
