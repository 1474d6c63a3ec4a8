#!/usr/bin/env bash
# The inner policy's fast path against its arithmetic limit, in one run: faer's and PyTorch's
# 2048³ f32 GEMM rates at 1 and 2 threads, then the fast-path criterion bench (small preset and
# paper shape, batch 1), then one line per row: analytic FLOPs (the formula in
# docs/benchmarks.md), the limit = FLOPs ÷ the better GEMM rate at the same threads, the
# measured median and their ratio.
#   python3 -m venv /tmp/torchvenv && /tmp/torchvenv/bin/pip install torch
#   benches/peers/inner_limit.sh [PYTHON]
set -euo pipefail
cd "$(dirname "$0")/../.."
python=${1:-/tmp/torchvenv/bin/python}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
grep -m1 "model name" /proc/cpuinfo
cargo build --release -q -p nestdex-nn --example gemm_rate
target/release/examples/gemm_rate 2048 5 | tee "$scratch/gemm.jsonl"
"$python" benches/peers/gemm_rate.py 2048 5 | tee -a "$scratch/gemm.jsonl"
cargo bench -q -p nestdex-act --bench inner_policy -- --warm-up-time 1 --measurement-time 5 fast \
    > /dev/null 2>&1
python3 - "$scratch/gemm.jsonl" <<'PY'
import json, sys
rates = {}
for line in open(sys.argv[1]):
    r = json.loads(line)
    rates[r["threads"]] = max(rates.get(r["threads"], 0), r["gflops"])

def flops(d, ff, enc, dec, h, H, dof):
    """Multiply-adds × 2 of FastInner::forward (docs/benchmarks.md)."""
    f = 2 * h * 2 * dof * d                               # input projection
    f += enc * (8 * h * d * d + 4 * h * h * d + 4 * h * d * ff)
    f += dec * (8 * H * d * d + 4 * H * H * d             # self-attention
                + 4 * H * d * d + 4 * h * d * d + 4 * H * h * d  # cross-attention
                + 4 * H * d * ff)
    f += 2 * H * d * dof                                  # head
    return f

shapes = {"small": (256, 1024, 4, 1, 30, 30, 20), "paper": (512, 3200, 4, 1, 30, 30, 20)}
for name, shape in shapes.items():
    for threads in (1, 2):
        est = json.load(open(f"target/criterion/inner_forward_fast_{name}_h30_H30_threads{threads}/new/estimates.json"))
        ms = est["median"]["point_estimate"] / 1e6
        f = flops(*shape)
        limit = f / (rates[threads] * 1e9) * 1e3
        print(json.dumps({"shape": name, "threads": threads, "mflop": round(f / 1e6, 1),
                          "gemm_gflops": rates[threads], "limit_ms": round(limit, 2),
                          "fast_ms": round(ms, 2), "ratio": round(ms / limit, 2)}))
PY
