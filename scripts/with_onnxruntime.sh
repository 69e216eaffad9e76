#!/usr/bin/env bash
# Runs the command it is given with ORT_DYLIB_PATH set to ONNX Runtime from the PyPI wheel
# (installed into target/ort-venv on first use by install_onnxruntime.sh) and
# OSIL_TEXT_DETECTOR set to the real network the tests run (install_text_detector.sh),
# OSIL_REAL_MODELS to the directory of the neural localiser's real weights (DINOv2-S and
# MobileSAM, install_real_models.sh), OSIL_FRANKA_PYTHON to a Python with the official
# Franka client (install_franka_clients.sh), OSIL_MCAP_PYTHON to one with Foxglove's MCAP
# reader (install_mcap_reader.sh), and the MuJoCo library from its wheel for the MuJoCo world
# the tests build and run (install_mujoco.sh: MUJOCO_DYNAMIC_LINK_DIR, LD_LIBRARY_PATH):
#   bash scripts/with_onnxruntime.sh cargo test --workspace
set -euo pipefail
here="$(dirname "$0")"
ORT_DYLIB_PATH="$(bash "$here/install_onnxruntime.sh")"
OSIL_TEXT_DETECTOR="$(bash "$here/install_text_detector.sh")"
OSIL_REAL_MODELS="$(bash "$here/install_real_models.sh")"
OSIL_FRANKA_PYTHON="$(bash "$here/install_franka_clients.sh")"
OSIL_MCAP_PYTHON="$(bash "$here/install_mcap_reader.sh")"
export ORT_DYLIB_PATH OSIL_TEXT_DETECTOR OSIL_REAL_MODELS OSIL_FRANKA_PYTHON OSIL_MCAP_PYTHON
exec bash "$here/with_mujoco.sh" "$@"
