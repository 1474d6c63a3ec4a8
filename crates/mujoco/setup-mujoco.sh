#!/usr/bin/env bash
# Makes MuJoCo 3.17.0's shared library available for `nestdex-mujoco --features engine`, from
# PyPI's `mujoco==3.17.0` wheel (the version mujoco-rs 7.0.0 binds), without a system install.
#
#   crates/mujoco/setup-mujoco.sh DIR      # a venv in DIR/venv, the library linked in DIR/lib
#   export MUJOCO_DYNAMIC_LINK_DIR=DIR/lib LD_LIBRARY_PATH=DIR/lib
#   cargo test -p nestdex-mujoco --features engine
set -euo pipefail
dir="${1:?usage: setup-mujoco.sh DIR}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
if [ ! -x "$dir/venv/bin/python" ]; then
    python3 -m venv "$dir/venv"
fi
"$dir/venv/bin/pip" install --quiet "mujoco==3.17.0"
lib="$("$dir/venv/bin/python" -c 'import mujoco, os; print(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so.3.17.0"))')"
[ -f "$lib" ] || { echo "the mujoco wheel has no $lib" >&2; exit 1; }
mkdir -p "$dir/lib"
ln -sf "$lib" "$dir/lib/libmujoco.so.3.17.0"
ln -sf "$lib" "$dir/lib/libmujoco.so"
echo "$dir/lib"
