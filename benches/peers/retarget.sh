#!/usr/bin/env bash
# dex-retargeting 0.5.0 and nestdex on the recorded 621-frame human sequence, back to back, in
# one run: the peer writes its per-frame solutions and times to a scratch directory, then
# nestdex retargets the same frames with the same configs and prints one JSON line per config
# with both times, their ratio and both objectives.
#   python3 -m venv /tmp/dexvenv && /tmp/dexvenv/bin/pip install dex_retargeting==0.5.0 torch
#   benches/peers/retarget.sh [SHARED_DIR] [PYTHON]
set -euo pipefail
cd "$(dirname "$0")/../.."
shared=${1:-../shared}
python=${2:-/tmp/dexvenv/bin/python}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
cargo build --release -q -p nestdex-retarget --example dex_parity
grep -m1 "model name" /proc/cpuinfo
"$python" benches/peers/retarget_dex.py --shared "$shared" --out "$scratch" 2>/dev/null
target/release/examples/dex_parity "$scratch" "$shared" 5
