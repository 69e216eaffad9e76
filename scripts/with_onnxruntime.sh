#!/usr/bin/env bash
# Runs the command it is given with ORT_DYLIB_PATH set to ONNX Runtime from the PyPI wheel
# (installed into target/ort-venv on first use by install_onnxruntime.sh) and
# OSIL_TEXT_DETECTOR set to the real network the tests run (install_text_detector.sh):
#   bash scripts/with_onnxruntime.sh cargo test --workspace
set -euo pipefail
here="$(dirname "$0")"
ORT_DYLIB_PATH="$(bash "$here/install_onnxruntime.sh")"
OSIL_TEXT_DETECTOR="$(bash "$here/install_text_detector.sh")"
export ORT_DYLIB_PATH OSIL_TEXT_DETECTOR
exec "$@"
