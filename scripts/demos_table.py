#!/usr/bin/env python3
"""The README's "over many demonstrations" table from `trials --demos K` reports: one row per
report (task, planner, success over every trial — a refused demonstration's counted failed —,
the spread per demonstration, ΔT estimates per subtask, final error, the demonstrations below
100 % with their failures, wall time).

Usage: demos_table.py DIR/report.json ...
"""
import json
import sys


def row(path):
    r = json.load(open(path))
    below = []
    for d in r["demos"]:
        if d.get("refused"):
            below.append(f"{d['seed']}: refused at planning")
        elif d["success_rate"] < 1.0:
            why = ", ".join(f"{k} ×{n}" for k, n in d["failures"].items())
            below.append(f"{d['seed']}: {d['success_rate'] * 100:.0f} % ({why})")
    spread = r["demo_spread"]
    return "| {} | {} | **{:.0f} %** | {:.0f}–{:.0f} % | {:.2f} | {:.2f} mm / {:.2f}° ({:.1f} mm / {:.2f}°) | {} | {:.0f} s |".format(
        r["task"],
        r["planner"],
        r["success_rate"] * 100,
        spread["min_success_rate"] * 100,
        spread["max_success_rate"] * 100,
        r["mean_iterations"],
        r["mean_final_error_m"] * 1e3,
        r["mean_final_error_deg"],
        r["max_final_error_m"] * 1e3,
        r["max_final_error_deg"],
        "; ".join(below) or "—",
        r["wall_s"],
    )


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    print("| task | planner | success | per demonstration | ΔT / subtask | final error mean (max) | demonstrations below 100 % | wall |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sys.argv[1:]:
        print(row(path))


if __name__ == "__main__":
    main()
