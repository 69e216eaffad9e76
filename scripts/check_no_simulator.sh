#!/usr/bin/env bash
# Builds the deployment binaries without the `sim` feature and proves they carry no
# simulator: no symbol of the simulator crates (osil_sim, osil_fake_robot) and none of the
# simulated backends' or commands' code is linked in. With default features, the same check
# finds them (so the check can tell). Usage: check_no_simulator.sh [--release]
set -euo pipefail
cd "$(dirname "$0")/.."
profile=debug
flags=()
if [ "${1:-}" = "--release" ]; then profile=release; flags=(--release); fi
count() {
  nm --demangle --defined-only "$1" | grep -cE 'osil_sim::|osil_fake_robot::|MockArm|SimRig|run_trials' || true
}
cargo build "${flags[@]}" -p perception_sidecar -p rt_controller --no-default-features
for bin in perception_sidecar rt_controller; do
  n=$(count "target/$profile/$bin")
  echo "$bin (--no-default-features): $n simulator symbols"
  [ "$n" -eq 0 ] || { echo "error: $bin links simulator code" >&2; exit 1; }
done
# A deployment build refuses the simulated backends by name, before anything starts.
out=$(target/$profile/rt_controller --config config/mock.toml hold --seconds 0 2>&1 || true)
echo "$out" | grep -q 'built without the `sim` feature' \
  || { echo "error: the deployment rt_controller did not refuse the mock backend: $out" >&2; exit 1; }
# `run` and `calibrate` are deployment commands (a real camera, a real arm); only their
# simulated camera goes, as do the commands that exist only in simulation.
target/$profile/perception_sidecar --help | grep -qE '^  (trials|teach) ' \
  && { echo "error: the deployment perception_sidecar offers simulator commands" >&2; exit 1; }
for cmd in "run PLAN" "calibrate --out FILE"; do
  # shellcheck disable=SC2086 # the command and its required argument, split on purpose
  out=$(target/$profile/perception_sidecar $cmd --config config/mock.toml --camera sim 2>&1 || true)
  echo "$out" | grep -q "invalid value 'sim'" \
    || { echo "error: the deployment perception_sidecar ${cmd%% *} accepts --camera sim: $out" >&2; exit 1; }
done
echo "deployment binaries: no simulator"
