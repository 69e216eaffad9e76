#!/usr/bin/env bash
# Re-plans every demonstration a `trials --demos K` run taught (OUT/demos/*/demo) with the offline
# planner, and prints per subtask where its execution begins against the teacher's truth
# (`ground_truth.json`: s later, + / earlier, −) and how far above the interaction its keyframe
# lies. For checking a planner change over many demonstrations without running trials:
#   bash scripts/replan_demos.sh target/debug/perception_sidecar target/replan OUT1 OUT2 …
set -euo pipefail
bin="$1" out="$2"; shift 2
mkdir -p "$out"
for run in "$@"; do
  for demo in "$run"/demos/*/demo; do
    name="$(basename "$run")_$(basename "$(dirname "$demo")")"
    rm -rf "${out:?}/$name"
    if ! "$bin" plan "$demo" --out "$out/$name" > "$out/$name.log" 2>&1; then
      echo "$name refused: $(tail -n 1 "$out/$name.log")"
      continue
    fi
    python3 - "$demo" "$out/$name" "$name" <<'PY'
import json, sys
demo, plan, name = sys.argv[1:]
truth = json.load(open(f"{demo}/ground_truth.json"))["subtasks"]
evidence = json.load(open(f"{plan}/evidence.json"))["subtasks"]
subtasks = json.load(open(f"{plan}/plan.json"))["subtasks"]
rate = json.load(open(f"{demo}/meta.json"))["frame_rate_hz"]
cells = []
for e, t, s in zip(evidence, truth, subtasks):
    late_s = (e["phases_frames"]["execute"] - t["execute_frame"]) / rate
    # Both in the robot base frame: the keyframe's O_T_EE and the interaction's TCP.
    above_m = s["keyframe_pose"][2][3] - e["interaction"]["point"][2]
    cells.append(f"{late_s:+.1f} s, keyframe {above_m * 100:.0f} cm up")
print(f"{name:<26}", " | ".join(cells))
PY
  done
done
