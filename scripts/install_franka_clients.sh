#!/usr/bin/env bash
# Installs two Franka clients from their PyPI wheels into the project-local virtual environment
# target/franka-venv and prints its Python, for OSIL_FRANKA_PYTHON: the official pylibfranka
# 0.21.3 (libfranka 0.21.3, FCI protocol 10, its libraries bundled) and franka-rs 0.4.0's
# Python wheel (protocol 10, falling back to 5 for a Panda). The tests run
# scripts/judge_fake_franka.py with them against the fake Franka.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/franka-venv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
"$venv/bin/pip" install -q "pylibfranka==0.21.3" "franka-rs==0.4.0" >&2
"$venv/bin/python" -c 'import pylibfranka, franka' >&2
echo "$venv/bin/python"
