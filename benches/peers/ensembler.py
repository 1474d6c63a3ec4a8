#!/usr/bin/env python3
"""The LeRobot-style temporal-ensembler update in PyTorch: the peer of nestdex's ensembler step.

LeRobot's ACT policy ensembles chunks online (ACT's Algorithm 2): it keeps the running weighted
mean of every future step's predictions and, per control step, folds the new (1, H, D) chunk
into it with exponential weights w_i = exp(-m * i) (w_0 the oldest), appends the chunk's last
row, and pops the first row as the command. This script implements that update with torch
tensor operations as LeRobot does (batch 1, float32, m = 0.01), fills the window, then times
`--steps` updates after a warm-up and prints one JSON line per (H, D):
    {"peer": "torch", "h": 100, "d": 34, "threads": 1, "us_per_step": ...}

    pip install torch
    python3 benches/peers/ensembler.py --threads 1
"""

import argparse
import json
import time

import torch


class OnlineEnsembler:
    """ACT's online temporal ensemble, in LeRobot's tensor formulation."""

    def __init__(self, coeff, horizon):
        self.horizon = horizon
        self.weights = torch.exp(-coeff * torch.arange(horizon))
        self.cumsum = torch.cumsum(self.weights, dim=0)
        self.mean = None
        self.count = None

    def update(self, chunk):
        if self.mean is None:
            self.mean = chunk.clone()
            self.count = torch.ones((self.horizon, 1), dtype=torch.long)
        else:
            self.mean *= self.cumsum[self.count - 1]
            self.mean += chunk[:, :-1] * self.weights[self.count]
            self.mean /= self.cumsum[self.count]
            self.count = torch.clamp(self.count + 1, max=self.horizon)
            self.mean = torch.cat([self.mean, chunk[:, -1:]], dim=1)
            self.count = torch.cat([self.count, torch.ones_like(self.count[-1:])])
        action = self.mean[:, 0]
        self.mean = self.mean[:, 1:]
        self.count = self.count[1:]
        return action


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--shapes", default="30x20,100x34")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    for shape in args.shapes.split(","):
        h, d = (int(x) for x in shape.split("x"))
        e = OnlineEnsembler(0.01, h)
        chunk = torch.sin(torch.arange(h * d, dtype=torch.float32) * 0.001).reshape(1, h, d)
        with torch.inference_mode():
            for _ in range(2 * h):
                e.update(chunk)
            t0 = time.perf_counter()
            for _ in range(args.steps):
                e.update(chunk)
            dt = time.perf_counter() - t0
        print(json.dumps({"peer": "torch " + torch.__version__, "h": h, "d": d,
                          "threads": args.threads, "us_per_step": dt / args.steps * 1e6}))


if __name__ == "__main__":
    main()
