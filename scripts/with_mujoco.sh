#!/usr/bin/env bash
# Runs the command it is given with the MuJoCo library from the PyPI wheel (install_mujoco.sh)
# set up: MUJOCO_DYNAMIC_LINK_DIR for building the `mujoco` feature, LD_LIBRARY_PATH for
# running what links it. For example, the MuJoCo world's trials:
#   bash scripts/with_mujoco.sh cargo run --release -p perception_sidecar --features mujoco -- \
#     trials --world mujoco --task press_button --trials 5 --out target/trials/mujoco
set -euo pipefail
MUJOCO_DYNAMIC_LINK_DIR="$(bash "$(dirname "$0")/install_mujoco.sh")"
export MUJOCO_DYNAMIC_LINK_DIR
export LD_LIBRARY_PATH="$MUJOCO_DYNAMIC_LINK_DIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
exec "$@"
