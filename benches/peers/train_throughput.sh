#!/usr/bin/env bash
# Runs every row of docs/benchmarks.md's training-throughput table in one go, the PyTorch peer
# then nestdex for each shape and thread count, and prints one JSON line per measurement.
# PyTorch runs twice per row: with glibc's default malloc settings (as it is installed) and with
# the settings nestdex_nn::reuse_freed_buffers applies to its own process (GLIBC_TUNABLES).
#   pip install torch numpy
#   cargo build --release -p nestdex-act --example train_throughput
#   benches/peers/train_throughput.sh > /tmp/tp.jsonl
#   python3 benches/peers/train_throughput_table.py /tmp/tp.jsonl
# REPEATS (default 3) runs each row's three measurements that many times, alternating, so a
# drift in the machine's speed lands on both sides; the table script takes the median ratio.
set -euo pipefail
repeats=${REPEATS:-3}
cd "$(dirname "$0")/../.."
bin=target/release/examples/train_throughput
peer=benches/peers/train_throughput.py
kept="glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=1073741824"
for threads in 1 2; do
    for shape in "outer 20 30" "outer 100 30" "inner 30 10"; do
        set -- $shape
        model=$1 horizon=$2 steps=$3
        for _ in $(seq "$repeats"); do
            python3 "$peer" --model "$model" --horizon "$horizon" --threads "$threads" \
                --steps "$steps" --warmup 3 --json | sed 's/^{/{"malloc": "default", /'
            GLIBC_TUNABLES=$kept python3 "$peer" --model "$model" --horizon "$horizon" \
                --threads "$threads" --steps "$steps" --warmup 3 --json |
                sed 's/^{/{"malloc": "kept", /'
            RAYON_NUM_THREADS=$threads CANDLE_NUM_THREADS=1 "$bin" "$model" "$horizon" "$steps"
        done
    done
done
