#!/usr/bin/env bash
# Installs the MuJoCo 3.17.0 library and headers from the PyPI wheel `mujoco==3.17.0` (no other
# download; pip checks the wheel's hash against the index) into target/mujoco/{lib,include}
# and prints the library's directory, for mujoco-rs's MUJOCO_DYNAMIC_LINK_DIR and for the
# loader:   export MUJOCO_DYNAMIC_LINK_DIR="$(bash scripts/install_mujoco.sh)"
# The MuJoCo world (`--world mujoco`, the `mujoco` cargo feature) links this library;
# scripts/with_mujoco.sh runs a command with it set up.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
prefix="$root/target/mujoco"
lib="$prefix/lib/libmujoco.so.3.17.0"
if [ ! -s "$lib" ]; then
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  python3 -m pip download -q --no-deps --only-binary=:all: "mujoco==3.17.0" -d "$tmp" >&2
  wheel="$(ls "$tmp"/mujoco-3.17.0-*.whl)"
  python3 - "$wheel" "$prefix" <<'PY'
import pathlib, shutil, sys, zipfile
wheel, prefix = sys.argv[1], pathlib.Path(sys.argv[2])
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if name == "mujoco/libmujoco.so.3.17.0":
            dest = prefix / "lib" / "libmujoco.so.3.17.0"
        elif name.startswith("mujoco/include/mujoco/") and not name.endswith("/"):
            dest = prefix / "include" / name[len("mujoco/include/"):]
        else:
            continue
        dest.parent.mkdir(parents=True, exist_ok=True)
        with z.open(name) as src, open(dest, "wb") as out:
            shutil.copyfileobj(src, out)
PY
  ln -sf libmujoco.so.3.17.0 "$prefix/lib/libmujoco.so"
fi
echo "$prefix/lib"
