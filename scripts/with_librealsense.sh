#!/usr/bin/env bash
# Runs the command it is given against the real librealsense from the pyrealsense2 wheels
# (made usable by install_librealsense.sh on first use): the `realsense` feature links
# against 2.56.5 (what realsense-sys binds) and runs on $OSIL_LIBREALSENSE (2.56 by default,
# or 2.59, which also plays .db3 recordings):
#   bash scripts/with_librealsense.sh cargo test -p perception_sidecar --features realsense --test realsense_playback
#   OSIL_LIBREALSENSE=2.59 bash scripts/with_librealsense.sh cargo test …
set -euo pipefail
here="$(dirname "$0")"
link="$(bash "$here/install_librealsense.sh" 2.56)"
run="$(bash "$here/install_librealsense.sh" "${OSIL_LIBREALSENSE:-2.56}")"
export OSIL_LIBREALSENSE="${OSIL_LIBREALSENSE:-2.56}"
export PKG_CONFIG_PATH="$link${PKG_CONFIG_PATH:+:$PKG_CONFIG_PATH}"
export LD_LIBRARY_PATH="$run${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
exec "$@"
