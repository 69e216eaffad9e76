#!/usr/bin/env python3
"""Trials with a calibrated hand-eye transform beside trials with the true one.

Reads what `calibration_table.py --out DIR` left (`truth_K.json`, `calibrated_K_BODY.json`),
and for each truth K and task runs `perception_sidecar trials` with the simulated camera
mounted at the truth (`--sim-hand-eye`), once mapping ΔT_cam through the truth itself and once
through the calibration (`--hand-eye`; the demonstration records that calibration too), and
prints both as a Markdown table: success, ΔT estimates per subtask, final alignment error.

    python3 scripts/calibrated_trials.py --from DIR [--body red_block] [--tasks stack_blocks,tea]
        [--trials 5] [--seed 1] [--bin target/release] [--out DIR2] [--with-nominal]

With --with-nominal, a third column maps ΔT_cam through the nominal mount (what a user without
a calibration would run with).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

from calibration_table import apart


def trials(args, repo, task, out, truth, hand_eye):
    """Runs the trials (in the repository, for its configs); their report (or None when the
    command failed) and its words."""
    cmd = [os.path.join(os.path.abspath(args.bin), "perception_sidecar"), "trials", "--task", task,
           "--trials", str(args.trials), "--seed", str(args.seed), "--out", out,
           "--sim-hand-eye", truth, "--hand-eye", hand_eye]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=repo)
    if run.returncode != 0:
        return None, run.stderr.strip()[-200:]
    return json.load(open(os.path.join(out, "report.json"))), ""


def cell(report, words):
    if report is None:
        return f"failed: {words}"
    return (f"{report['success_rate'] * 100:.0f} %, {report['mean_iterations']:.2f} ΔT/subtask, "
            f"{report['mean_final_error_m'] * 1e3:.2f} mm / {report['mean_final_error_deg']:.2f}°")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--from", dest="source", required=True, help="a calibration_table.py --out directory (one seed's)")
    p.add_argument("--body", default="red_block")
    p.add_argument("--tasks", default="stack_blocks,tea")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--bin", default="target/release")
    p.add_argument("--out", default=None)
    p.add_argument("--with-nominal", action="store_true")
    args = p.parse_args()
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = os.path.abspath(args.out or tempfile.mkdtemp(prefix="osil-calibrated-trials-"))
    args.source = os.path.abspath(args.source)
    nominal_file = os.path.join(repo, "config/hand_eye_d435.json")
    nominal = json.load(open(nominal_file))["T_ee_cam"]
    header = "| task | truth | calibration from truth | with the truth | with the calibration |"
    rule = "|---|---|---|---|---|"
    if args.with_nominal:
        header += " with the nominal |"
        rule += "---|"
    print(header)
    print(rule)
    worst = 1.0
    k = 0
    while os.path.exists(os.path.join(args.source, f"truth_{k}.json")):
        truth_file = os.path.join(args.source, f"truth_{k}.json")
        calibrated_file = os.path.join(args.source, f"calibrated_{k}_{args.body}.json")
        truth = json.load(open(truth_file))["T_ee_cam"]
        mm, deg = apart(json.load(open(calibrated_file))["T_ee_cam"], truth)
        for task in args.tasks.split(","):
            runs = [("truth", truth_file), ("calibrated", calibrated_file)]
            if args.with_nominal:
                runs.append(("nominal", nominal_file))
            cells = []
            for name, hand_eye in runs:
                report, words = trials(args, repo, task, os.path.join(out, f"{task}_{k}_{name}"), truth_file, hand_eye)
                cells.append(cell(report, words))
                if name == "calibrated":
                    worst = min(worst, report["success_rate"] if report else 0.0)
            print(f"| {task} | {k} | {mm:.2f} mm / {deg:.3f}° | " + " | ".join(cells) + " |", flush=True)
        k += 1
    nmm, ndeg = apart(nominal, truth) if k else (0, 0)
    print(f"\n(outputs in {out}; the last truth is {nmm:.1f} mm / {ndeg:.2f}° from the nominal)")
    return 0 if k and worst >= 0.8 else 1


if __name__ == "__main__":
    sys.exit(main())
