#!/usr/bin/env python3
"""Markerless hand-eye calibration in simulation, against known truths.

For each object (a scene and a body in it) and each true mount (each at least 1 cm and 3 deg
from the nominal one), mounts the simulated camera at the truth (`--sim-hand-eye`), plans the
visits with the nominal calibration, runs `perception_sidecar calibrate --json` against a mock
`rt_controller serve` on the virtual clock, and prints the result's distance from the truth
(and the nominal's, the closed form's and the refinement's over the motions from the first
view alone) as a Markdown table, with the residuals and the conditioning.

    python3 scripts/calibration_table.py [--bin target/release] [--out DIR] [--objects TASK:BODY,...] [--calibrate-args "..."] [--seeds 0,1,...]

With --seeds, one table per seed (`calibrate --seed S`: the scene's randomisation and the sensor
noise) and a summary over all of them: how many land within 1 mm / 0.2 deg, and the median,
90th percentile and worst distance from the truth.

Exit 1 if any calibration lands farther than 1 mm / 0.2 deg from its truth.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

OBJECTS = [
    ("stack_blocks", "red_block"),
    ("wipe", "eraser"),
    ("press_button", "button"),
]

# (translation in mm, rotation axis, rotation in degrees), applied on the nominal's right.
PERTURBATIONS = [
    ((10.0, -4.0, 3.0), (1.0, 1.0, 0.0), 3.0),
    ((-8.0, 9.0, 5.0), (0.0, 1.0, 1.0), 4.0),
    ((6.0, 6.0, -10.0), (1.0, 0.0, -1.0), 3.5),
]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def rotation(axis, deg):
    n = math.sqrt(sum(c * c for c in axis))
    x, y, z = (c / n for c in axis)
    t = math.radians(deg)
    c, s, v = math.cos(t), math.sin(t), 1 - math.cos(t)
    return [
        [c + x * x * v, x * y * v - z * s, x * z * v + y * s],
        [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
        [z * x * v - y * s, z * y * v + x * s, c + z * z * v],
    ]


def transform(r, t):
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def inverse(m):
    r = [[m[j][i] for j in range(3)] for i in range(3)]
    t = [-sum(r[i][k] * m[k][3] for k in range(3)) for i in range(3)]
    return transform(r, t)


def apart(a, b):
    """Translation (mm) and rotation (deg) of a^-1 b."""
    e = matmul(inverse(a), b)
    mm = 1e3 * math.sqrt(sum(e[i][3] ** 2 for i in range(3)))
    cos = max(-1.0, min(1.0, (e[0][0] + e[1][1] + e[2][2] - 1) / 2))
    return mm, math.degrees(math.acos(cos))


def controller_config(repo, instance):
    text = open(os.path.join(repo, "config/mock.toml")).read()
    lines = []
    section = None
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            section = stripped
        if section == "[link]" and stripped.startswith("instance"):
            line = f'instance = "{instance}"'
        if section == "[arm.sim]" and stripped.startswith("pacing"):
            line = 'pacing = "virtual"'
        lines.append(line)
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bin", default="target/release")
    p.add_argument("--out", default=None)
    p.add_argument("--calibrate-args", default="", help="more arguments for calibrate (e.g. \"--poses 24\")")
    p.add_argument("--objects", default=None, help="TASK:BODY,... (default: %s)" % ",".join(f"{t}:{b}" for t, b in OBJECTS))
    p.add_argument("--seeds", default=None, help="S,S,... : a table per seed and a summary over them")
    args = p.parse_args()
    objects = [tuple(o.split(":")) for o in args.objects.split(",")] if args.objects else OBJECTS
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = args.out or tempfile.mkdtemp(prefix="osil-calibration-")
    if args.seeds is None:
        errors = table(args, objects, repo, out, args.calibrate_args)
    else:
        errors = []
        for seed in args.seeds.split(","):
            print(f"\nseed {seed}:")
            errors += table(args, objects, repo, os.path.join(out, f"seed{seed}"),
                            f"--seed {seed} {args.calibrate_args}")
        within = sum(1 for mm, deg in errors if mm <= 1.0 and deg <= 0.2)
        q = lambda v, f: sorted(v)[min(len(v) - 1, int(len(v) * f))]
        mms, degs = [e[0] for e in errors], [e[1] for e in errors]
        print(f"\nover seeds {args.seeds}: {within}/{len(errors)} within 1 mm / 0.2°; "
              f"from the truth p50 {q(mms, 0.5):.2f} mm / {q(degs, 0.5):.3f}°, "
              f"p90 {q(mms, 0.9):.2f} mm / {q(degs, 0.9):.3f}°, worst {max(mms):.2f} mm / {max(degs):.3f}°")
    return 0 if all(mm <= 1.0 and deg <= 0.2 for mm, deg in errors) else 1


def table(args, objects, repo, out, calibrate_args):
    """Calibrates every object on every truth into `out` and prints the table; each
    calibration's (mm, deg) from its truth (inf for a refused one)."""
    os.makedirs(out, exist_ok=True)
    nominal = json.load(open(os.path.join(repo, "config/hand_eye_d435.json")))["T_ee_cam"]
    rows, errors = [], []
    for k, (t_mm, axis, deg) in enumerate(PERTURBATIONS):
        truth = matmul(nominal, transform(rotation(axis, deg), [c / 1e3 for c in t_mm]))
        truth_file = os.path.join(out, f"truth_{k}.json")
        json.dump({"version": 1, "T_ee_cam": truth}, open(truth_file, "w"))
        for task, body in objects:
            instance = f"calib-{os.getpid()}-{k}-{body}"
            config = os.path.join(out, f"{instance}.toml")
            open(config, "w").write(controller_config(repo, instance))
            log = open(os.path.join(out, f"{instance}.log"), "w")
            ctl = subprocess.Popen([os.path.join(args.bin, "rt_controller"), "--config", config, "serve"], stdout=log, stderr=log)
            try:
                time.sleep(1.0)
                result = os.path.join(out, f"calibrated_{k}_{body}.json")
                started = time.time()
                run = subprocess.run(
                    [os.path.join(args.bin, "perception_sidecar"), "calibrate", "--config", config,
                     "--camera", "sim", "--task", task, "--start-at", body, "--sim-hand-eye", truth_file,
                     "--out", result, "--json"] + calibrate_args.split(),
                    capture_output=True, text=True)
                seconds = time.time() - started
            finally:
                ctl.terminate()
                ctl.wait()
            if run.returncode != 0:
                rows.append(f"| {body} | {k} | refused: {run.stderr.strip()[:160]} | | | | | |")
                errors.append((math.inf, math.inf))
                continue
            c = json.loads(run.stdout)
            open(result.replace(".json", ".report.json"), "w").write(run.stdout)
            mm, deg = apart(c["T_ee_cam"], truth)
            nmm, ndeg = apart(nominal, truth)
            cmm, cdeg = apart(c["closed_form"], truth)
            fmm, fdeg = apart(c["from_first_view"], truth)
            res = [v["residual"] for v in c["views"] if v.get("residual")]
            med = sorted(r["mm"] for r in res)[len(res) // 2] if res else float("nan")
            rows.append(
                f"| {body} | {k} | {nmm:.1f} mm / {ndeg:.2f}° | {cmm:.2f} mm / {cdeg:.3f}° | {fmm:.2f} mm / {fdeg:.3f}° | **{mm:.2f} mm / {deg:.3f}°** "
                f"| {len(res)} views, median residual {med:.2f} mm | {c['conditioning']['second_axis']:.2f} / {c['conditioning']['third_axis']:.2f} | {seconds:.0f} s |")
            errors.append((mm, deg))
    print("| object | truth | nominal from truth | closed form from truth | refined on the first view's motions | refined over all pairs | views | axis spread | time |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    worst = (max(e[0] for e in errors), max(e[1] for e in errors))
    print(f"\nworst: {worst[0]:.2f} mm / {worst[1]:.3f}° (outputs in {out})")
    return errors


if __name__ == "__main__":
    sys.exit(main())
