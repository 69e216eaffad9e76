#!/usr/bin/env bash
# Installs the official Franka client from its PyPI wheel — pylibfranka 0.21.3, libfranka
# 0.21.3 (FCI protocol 10) with its libraries bundled — into the project-local virtual
# environment target/franka-venv and prints its Python, for OSIL_FRANKA_PYTHON: the tests run
# scripts/judge_fake_franka.py with it against the fake Franka.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/franka-venv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
"$venv/bin/pip" install -q "pylibfranka==0.21.3" >&2
"$venv/bin/python" -c 'import pylibfranka' >&2
echo "$venv/bin/python"
