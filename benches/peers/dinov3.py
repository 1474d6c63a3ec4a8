#!/usr/bin/env python3
"""transformers' DINOv3 ViT (the peer of `cargo bench -p nestdex-vision --bench dinov3`): the
ViT-S/16 and ViT-B/16 shapes of the LVD-1689M checkpoints (4 register tokens, LayerScale, RoPE)
with seeded random weights, forward at 256 × 256 in `torch.inference_mode()` with the default
(sdpa) attention, after 3 warm-up calls; the median of `--calls` calls, one JSON line per
(variant, batch, threads):
    {"peer": "transformers 5.x / torch 2.x", "variant": "vits16", "batch": 1, "threads": 1, "ms": ...}

    pip install torch transformers
    python3 benches/peers/dinov3.py --threads 1,2 --batches 1,4
"""

import argparse
import json
import statistics
import time

import torch
import transformers
from transformers import DINOv3ViTConfig, DINOv3ViTModel

VARIANTS = {
    "vits16": dict(hidden_size=384, intermediate_size=1536, num_hidden_layers=12,
                   num_attention_heads=6),
    "vitb16": dict(hidden_size=768, intermediate_size=3072, num_hidden_layers=12,
                   num_attention_heads=12),
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--variants", default="vits16,vitb16")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--batches", default="1,4")
    ap.add_argument("--calls", type=int, default=10)
    a = ap.parse_args()
    torch.manual_seed(0)
    peer = f"transformers {transformers.__version__} / torch {torch.__version__}"
    for name in a.variants.split(","):
        cfg = DINOv3ViTConfig(patch_size=16, num_register_tokens=4, layerscale_value=1e-5,
                              image_size=256, **VARIANTS[name])
        model = DINOv3ViTModel(cfg).eval()
        for threads in [int(t) for t in a.threads.split(",")]:
            torch.set_num_threads(threads)
            for batch in [int(b) for b in a.batches.split(",")]:
                x = torch.rand(batch, 3, 256, 256)
                with torch.inference_mode():
                    for _ in range(3):
                        model(pixel_values=x)
                    times = []
                    for _ in range(a.calls):
                        t0 = time.perf_counter()
                        model(pixel_values=x)
                        times.append((time.perf_counter() - t0) * 1e3)
                print(json.dumps({"peer": peer, "variant": name, "batch": batch,
                                  "threads": threads, "attn": cfg._attn_implementation,
                                  "ms": round(statistics.median(times), 2)}), flush=True)


if __name__ == "__main__":
    main()
