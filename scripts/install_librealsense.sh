#!/usr/bin/env bash
# Makes librealsense from a pyrealsense2 wheel on PyPI (no other download) usable as a C
# library, and prints the directory that holds it. Argument: 2.56 (default: 2.56.5, the
# version realsense-sys 2.56.5 binds, which plays ROS 1 .bag) or 2.59 (2.59.1, which also
# plays the ROS 2 .db3 that librealsense writes from 2.58 on). target/librealsense-<v>, with
#   librealsense2.so.2  → a copy of the wheel's module (it exports the whole rs2_* C API) with
#                         this SONAME, so that one build runs on either version, needing
#                         libpystub.so beside it (patchelf, also from PyPI);
#   librealsense2.so    → the same, what `-lrealsense2` links;
#   libpystub.so        → the CPython symbols the module leaves undefined, as aborting stubs
#                         (nothing outside Python calls them; the loader needs them);
#   realsense2.pc       → the pkg-config entry realsense-sys's build script probes.
# The wheels load Debian's libusb-1.0-0 and libudev1. scripts/with_librealsense.sh sets the
# environment from these directories.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
minor="${1:-2.56}"
case "$minor" in
  2.56) wheel=2.56.5.9235 ;;
  2.59) wheel=2.59.1.11053 ;;
  *) echo "librealsense $minor: only 2.56 and 2.59 are set up" >&2; exit 2 ;;
esac
venv="$root/target/rs-$minor-venv"
out="$root/target/librealsense-$minor"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
"$venv/bin/python" -c 'import pyrealsense2' 2>/dev/null \
  || "$venv/bin/pip" install -q "pyrealsense2==$wheel" numpy >&2
[ -x "$venv/bin/patchelf" ] || "$venv/bin/pip" install -q patchelf >&2
so=$(ls "$venv"/lib/python3*/site-packages/pyrealsense2/pyrealsense2.cpython-*.so)
lib="$out/librealsense2.so.2"
mkdir -p "$out"
if [ ! -s "$lib" ] || [ "$so" -nt "$lib" ]; then
  nm -D --undefined-only "$so" | awk '{print $NF}' | grep -E '^_?Py' \
    | sed 's/.*/void &(void) { __builtin_trap(); }/' > "$out/pystub.c"
  cc -shared -fPIC -o "$out/libpystub.so" "$out/pystub.c"
  cp "$so" "$lib.tmp"
  "$venv/bin/patchelf" --set-soname librealsense2.so.2 --add-needed libpystub.so \
    --set-rpath '$ORIGIN' "$lib.tmp"
  mv "$lib.tmp" "$lib"
fi
ln -sf librealsense2.so.2 "$out/librealsense2.so"
cat > "$out/realsense2.pc" <<PC
libdir=$out
Name: realsense2
Description: librealsense2 from the pyrealsense2 $wheel wheel
Version: ${wheel%.*}
Libs: -L\${libdir} -lrealsense2
Cflags:
PC
echo "$out"
