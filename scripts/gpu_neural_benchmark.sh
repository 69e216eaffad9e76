#!/usr/bin/env bash
# The GPU check of the neural localiser, for a workstation with an NVIDIA GPU and the models
# exported by scripts/export_models.py (paths in the config, default config/align_neural.toml):
# installs ONNX Runtime's GPU wheel (onnxruntime-gpu 1.31.1 with its CUDA and cuDNN wheels)
# into target/ort-gpu-venv, runs the per-ΔT benchmark (benches/neural_delta_t.rs) with the
# config's execution providers, and samples nvidia-smi every 50 ms for the peak GPU memory the
# run added. Compare with the paper: 0.351 s per ΔT and 7.22 GB for its PE-spatial pipeline
# on an RTX 4070 SUPER.
#   bash scripts/gpu_neural_benchmark.sh [CONFIG] [REPEATS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
config="${1:-config/align_neural.toml}"
repeats="${2:-30}"
cd "$root"
command -v nvidia-smi >/dev/null || { echo "nvidia-smi not found: this check needs an NVIDIA GPU" >&2; exit 2; }
venv="$root/target/ort-gpu-venv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q "onnxruntime-gpu[cuda,cudnn]==1.31.1"
eval "$("$venv/bin/python" - <<'PY'
import pathlib, site, onnxruntime
capi = pathlib.Path(onnxruntime.__file__).parent / "capi"
print(f'export ORT_DYLIB_PATH="{sorted(capi.glob("libonnxruntime.so*"))[-1]}"')
libs = sorted({str(p.parent) for s in site.getsitepackages() for p in pathlib.Path(s).glob("nvidia/*/lib/*.so*")})
print(f'export LD_LIBRARY_PATH="{":".join(libs)}:${{LD_LIBRARY_PATH:-}}"')
PY
)"
cargo bench -p perception_sidecar --bench neural_delta_t --no-run
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
log="$root/target/gpu_memory.csv"
nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 50 > "$log" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true' EXIT
sleep 1
cargo bench -p perception_sidecar --bench neural_delta_t -- --config "$config" --repeats "$repeats"
sleep 0.5
kill $sampler
awk 'NR == 1 { base = $1 } { if ($1 > peak) peak = $1 } END {
  printf "GPU memory: %d MiB before, peak %d MiB, added by the run %.2f GB (paper: 7.22 GB)\n", base, peak, (peak - base) * 1.048576 / 1000 }' "$log"
