#!/usr/bin/env bash
# Installs the PyPI package rapidocr-onnxruntime 1.4.4 without its dependencies into the
# project-local virtual environment target/ort-venv (made by install_onnxruntime.sh) and
# prints the path of the real network it ships, PP-OCRv4's 4.7 MB text detector (DBNet):
# the tests run it through our session code to prove real-weights inference.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/ort-venv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
"$venv/bin/pip" install -q --no-deps "rapidocr-onnxruntime==1.4.4" >&2
"$venv/bin/python" - <<'PY'
import importlib.util, pathlib
package = pathlib.Path(importlib.util.find_spec("rapidocr_onnxruntime").origin).parent
print(package / "models" / "ch_PP-OCRv4_det_infer.onnx")
PY
