#!/usr/bin/env bash
# Installs ONNX Runtime 1.31.1 from its PyPI wheel (no other download) into the project-local
# virtual environment target/ort-venv and prints the path of its shared library, for
# ORT_DYLIB_PATH:  export ORT_DYLIB_PATH="$(bash scripts/install_onnxruntime.sh)"
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/ort-venv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
"$venv/bin/pip" install -q "onnxruntime==1.31.1" >&2
"$venv/bin/python" - <<'PY'
import pathlib, onnxruntime
capi = pathlib.Path(onnxruntime.__file__).parent / "capi"
print(sorted(capi.glob("libonnxruntime.so*"))[-1])
PY
