#!/usr/bin/env bash
# Runs the command it is given with ORT_DYLIB_PATH set to ONNX Runtime from the PyPI wheel
# (installed into target/ort-venv on first use by install_onnxruntime.sh):
#   bash scripts/with_onnxruntime.sh cargo test --workspace
set -euo pipefail
ORT_DYLIB_PATH="$(bash "$(dirname "$0")/install_onnxruntime.sh")"
export ORT_DYLIB_PATH
exec "$@"
