#!/usr/bin/env bash
# DINOv3 ViT-S/16 at 256 × 256: transformers (benches/peers/dinov3.py) and nestdex's criterion
# bench back to back, at 1 and 2 threads (RAYON_NUM_THREADS for candle), batch 1 and 4; prints
# one JSON line per row with both medians and their ratio.
#   python3 -m venv /tmp/torchvenv && /tmp/torchvenv/bin/pip install torch transformers
#   benches/peers/dinov3.sh [PYTHON]
set -euo pipefail
cd "$(dirname "$0")/../.."
python=${1:-/tmp/torchvenv/bin/python}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
grep -m1 "model name" /proc/cpuinfo
cargo bench -q -p nestdex-vision --bench dinov3 --no-run 2>/dev/null
"$python" benches/peers/dinov3.py --variants vits16 --threads 1,2 --batches 1,4 2>/dev/null \
    | tee "$scratch/peer.jsonl"
for t in 1 2; do
    RAYON_NUM_THREADS=$t cargo bench -q -p nestdex-vision --bench dinov3 -- forward_256x256 \
        > /dev/null 2>&1
    for b in 1 4; do
        cp "target/criterion/dinov3_vits16_cpu_f32/forward_256x256_batch$b/new/estimates.json" \
            "$scratch/nestdex_t${t}_b$b.json"
    done
done
python3 - "$scratch" <<'PY'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
for line in open(d / "peer.jsonl"):
    p = json.loads(line)
    est = json.load(open(d / f"nestdex_t{p['threads']}_b{p['batch']}.json"))
    ms = est["median"]["point_estimate"] / 1e6
    print(json.dumps({"variant": p["variant"], "batch": p["batch"], "threads": p["threads"],
                      "peer_ms": p["ms"], "nestdex_ms": round(ms, 2),
                      "nestdex_over_peer": round(ms / p["ms"], 2), "peer": p["peer"]}))
PY
