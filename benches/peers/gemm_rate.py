#!/usr/bin/env python3
"""PyTorch's f32 GEMM rate on this machine: n × n × n `torch.mm` at 1 and 2 threads (best of
`reps` after one warm-up), one JSON line per thread count, the peer of
`cargo run --release -p nestdex-nn --example gemm_rate`. The better of the two rates at the same
threads is the denominator of the arithmetic limits in docs/benchmarks.md.

    pip install torch
    python3 benches/peers/gemm_rate.py 2048 5
"""

import json
import sys
import time

import torch


def main(n=2048, reps=5):
    a = torch.rand(n, n)
    b = torch.rand(n, n)
    for threads in (1, 2):
        torch.set_num_threads(threads)
        best = float("inf")
        for _ in range(reps + 1):
            t0 = time.perf_counter()
            torch.mm(a, b)
            best = min(best, time.perf_counter() - t0)
        print(json.dumps({"peer": f"torch {torch.__version__}", "n": n, "threads": threads,
                          "seconds": round(best, 4), "gflops": round(2 * n**3 / best / 1e9, 1)}))


if __name__ == "__main__":
    main(*[int(x) for x in sys.argv[1:3]])
