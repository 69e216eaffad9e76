#!/usr/bin/env python3
"""The "over many demonstrations" tables (docs/closed_loop.md, docs/mujoco_world.md) from `trials --demos K` reports: one row per
report (task, planner and localiser — and "MuJoCo" for a MuJoCo world's —, success over every trial — a refused demonstration's counted failed —,
the spread per demonstration, ΔT estimates per subtask, final error, the demonstrations below
100 % with their failures, wall time).

Usage: demos_table.py [--fitness N] DIR/report.json ...

With --fitness N, also the N converged alignments of lowest GICP fitness over all the reports,
each with its last estimate's error against the truth: how well fitness tells a false
convergence.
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
        f'{r["planner"]}, {r.get("localizer", "geometric")}'
        + (", MuJoCo" if r.get("world") == "mujoco" else ""),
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


def lowest_fitness(paths, n):
    converged = []
    for path in paths:
        r = json.load(open(path))
        for t in r["trials"]:
            for s in t["subtasks"]:
                if s["converged"] and s["fitness"] and s["estimate_errors"]:
                    mm, deg = s["estimate_errors"][-1]
                    converged.append((s["fitness"][-1], mm, deg, r["task"], s["name"], t["demo_seed"], t["index"]))
    converged.sort()
    print(f"\n{len(converged)} converged alignments; the {n} of lowest fitness:")
    for fitness, mm, deg, task, name, seed, index in converged[:n]:
        print(f"  fitness {fitness:.3f}: {mm:.1f} mm / {deg:.2f}° off — {task} demo {seed} trial {index}, {name}")


def main():
    args = sys.argv[1:]
    fitness = None
    if args[:1] == ["--fitness"]:
        fitness, args = int(args[1]), args[2:]
    if not args:
        sys.exit(__doc__)
    print("| task | planner, localiser | success | per demonstration | ΔT / subtask | final error mean (max) | demonstrations below 100 % | wall |")
    print("|---|---|---|---|---|---|---|---|")
    for path in args:
        print(row(path))
    if fitness:
        lowest_fitness(args, fitness)


if __name__ == "__main__":
    main()
