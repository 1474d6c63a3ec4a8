#!/usr/bin/env python3
"""PyTorch measurement peer: training throughput of NestDex's two small action-chunk policies.

This is NOT part of NestDex. It is a peer for a speed comparison: a replica, from torch.nn
built-ins, of the Rust models in crates/act/src/model.rs (with crates/nn layers and the
crates/vision conv encoder), trained on in-memory synthetic data, so that the Rust trainer's
samples/s can be compared with a straightforward PyTorch training loop on the same CPU.

  "outer" (tiny visuomotor): d=64, 4 heads, ff=256, 2 encoder + 1 decoder layers, horizon 20 or
          100, one 64x64 RGB camera (3 stride-2 3x3 convs 16/32/64 + avg-pool to 4x4 = 16 tokens),
          one arm-hand pair (state 54, action 27), batch 16.
          Parameters: 201,083 at H=20, 206,203 at H=100.
  "inner" (small proprioceptive): d=256, 8 heads, ff=1024, 4 encoder + 1 decoder layers,
          history 30, horizon 30, dof 20 (input [q, effort] = 40), batch 64.
          Parameters: 4,235,796.

Each timed step is a whole optimiser step: batch assembly from the in-memory dataset (numpy,
no DataLoader workers) + forward + masked L1 loss + backward + clip_grad_norm_(10) + AdamW.

Install (PyPI only):
    pip install torch numpy
Run:
    python3 train_throughput.py --model outer --horizon 100 --threads 1 --steps 30 --warmup 5
    python3 train_throughput.py --model inner --threads 1 --steps 30 --warmup 5 --json

Versions it was run with: Python 3.11.7, torch 2.15.0+cu132 (the default PyPI wheel, run on
CPU only; ATen parallel backend OpenMP, MKL 2024.2, oneDNN 3.13.3), numpy 2.4.6, on a shared
2-core x86_64 Linux machine.
"""

import argparse
import json
import math
import platform
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


# ---------------------------------------------------------------------------------------------
# Common pieces
# ---------------------------------------------------------------------------------------------


def sinusoidal(n: int, d: int) -> torch.Tensor:
    """Fixed positions [n, d]: pe[p, 2i] = sin(p*f_i), pe[p, 2i+1] = cos(p*f_i),
    f_i = 1 / 10000^(2i/d) (computed in f64 and rounded to f32, as the Rust side does)."""
    pe = np.zeros((n, d), dtype=np.float64)
    p = np.arange(n, dtype=np.float64)[:, None]
    i = np.arange(d // 2, dtype=np.float64)[None, :]
    freq = 1.0 / np.power(10000.0, 2.0 * i / d)
    pe[:, 0::2] = np.sin(p * freq)
    pe[:, 1::2] = np.cos(p * freq)
    return torch.from_numpy(pe.astype(np.float32))


class FeedForward(nn.Module):
    def __init__(self, d: int, ff: int):
        super().__init__()
        self.lin1 = nn.Linear(d, ff)
        self.lin2 = nn.Linear(ff, d)

    def forward(self, x):
        return self.lin2(F.relu(self.lin1(x)))


def mha(d: int, heads: int) -> nn.MultiheadAttention:
    return nn.MultiheadAttention(d, heads, dropout=0.0, bias=True, batch_first=True)


class EncoderLayer(nn.Module):
    """Post-norm; positions added to queries and keys only (ACT)."""

    def __init__(self, d: int, heads: int, ff: int):
        super().__init__()
        self.attn = mha(d, heads)
        self.ff = FeedForward(d, ff)
        self.norm1 = nn.LayerNorm(d, eps=1e-5)
        self.norm2 = nn.LayerNorm(d, eps=1e-5)

    def forward(self, x, pos):
        qk = x + pos
        x = self.norm1(x + self.attn(qk, qk, x, need_weights=False)[0])
        return self.norm2(x + self.ff(x))


class DecoderLayer(nn.Module):
    def __init__(self, d: int, heads: int, ff: int):
        super().__init__()
        self.self_attn = mha(d, heads)
        self.cross_attn = mha(d, heads)
        self.ff = FeedForward(d, ff)
        self.norm1 = nn.LayerNorm(d, eps=1e-5)
        self.norm2 = nn.LayerNorm(d, eps=1e-5)
        self.norm3 = nn.LayerNorm(d, eps=1e-5)

    def forward(self, tgt, qpos, mem, mpos):
        q = tgt + qpos
        tgt = self.norm1(tgt + self.self_attn(q, q, tgt, need_weights=False)[0])
        q = tgt + qpos
        k = mem + mpos
        tgt = self.norm2(tgt + self.cross_attn(q, k, mem, need_weights=False)[0])
        return self.norm3(tgt + self.ff(tgt))


class Core(nn.Module):
    """Encoder over the tokens, then decoder from the learned queries (which start the decoder
    and are also its query positions); memory positions = the encoder positions."""

    def __init__(self, d, heads, ff, enc_layers, dec_layers, horizon):
        super().__init__()
        self.encoder = nn.ModuleList([EncoderLayer(d, heads, ff) for _ in range(enc_layers)])
        self.decoder = nn.ModuleList([DecoderLayer(d, heads, ff) for _ in range(dec_layers)])
        self.query_embed = nn.Parameter(torch.randn(horizon, d))  # std 1

    def forward(self, tokens, pos):
        x = tokens
        for layer in self.encoder:
            x = layer(x, pos)
        b = x.shape[0]
        qpos = self.query_embed.unsqueeze(0)
        tgt = qpos.expand(b, -1, -1)
        for layer in self.decoder:
            tgt = layer(tgt, qpos, x, pos)
        return tgt


def masked_l1(pred, target, mask):
    """sum(|pred - target| * mask) / (sum(mask) * D); mask [B, H] of 0/1."""
    d = pred.shape[-1]
    diff = (pred - target).abs() * mask.unsqueeze(-1)
    return diff.sum() / (mask.sum().clamp(min=1.0) * d)


# ---------------------------------------------------------------------------------------------
# Outer (visuomotor) policy
# ---------------------------------------------------------------------------------------------


class ConvEncoder(nn.Module):
    """Stride-2 3x3 convs with ReLU, then average pooling to a grid x grid map whose cells are
    the tokens [B, grid^2, C] (row-major over the grid)."""

    def __init__(self, channels=(16, 32, 64), grid=4):
        super().__init__()
        convs, c_in = [], 3
        for c in channels:
            convs.append(nn.Conv2d(c_in, c, kernel_size=3, stride=2, padding=1))
            c_in = c
        self.convs = nn.ModuleList(convs)
        self.grid = grid

    def forward(self, x):
        for c in self.convs:
            x = F.relu(c(x))
        k = x.shape[-1] // self.grid
        if k != 1:
            x = F.avg_pool2d(x, kernel_size=k)
        b, c, gh, gw = x.shape
        return x.reshape(b, c, gh * gw).transpose(1, 2)


class OuterModel(nn.Module):
    def __init__(self, horizon, d=64, heads=4, ff=256, enc=2, dec=1, state_dim=54, action_dim=27,
                 pairs=1):
        super().__init__()
        self.backbone = ConvEncoder((16, 32, 64), grid=4)
        self.image_proj = nn.Linear(64, d)
        self.state_proj = nn.Linear(state_dim, d)
        self.pair_embed = nn.Parameter(torch.randn(pairs, d) * 0.02)
        self.core = Core(d, heads, ff, enc, dec, horizon)
        self.action_head = nn.Linear(d, pairs * action_dim)
        self.d = d

    def forward(self, images, state):
        # images [B, cams, 3, H, W] in [-1, 1]; state [B, pairs, state_dim]
        b, cams, c, h, w = images.shape
        t = self.backbone(images.reshape(b * cams, c, h, w))
        n = t.shape[1]
        img = self.image_proj(t.reshape(b, cams * n, t.shape[2]))
        st = self.state_proj(state) + self.pair_embed.unsqueeze(0)
        tokens = torch.cat([st, img], dim=1)
        pos = sinusoidal(tokens.shape[1], self.d)  # rebuilt each forward, as on the Rust side
        return self.action_head(self.core(tokens, pos))


class OuterData:
    """In-memory synthetic episodes: frames uint8 [N_frames, 64, 64, 3] (one every 5 steps),
    states f64 [T, 54], actions f64 [T, 27]."""

    def __init__(self, rng, horizon, episodes=20, steps=1100, frame_every=5, side=64,
                 state_dim=54, action_dim=27):
        self.h = horizon
        self.frame_every = frame_every
        self.frames, self.states, self.actions = [], [], []
        n_frames = (steps + frame_every - 1) // frame_every
        for _ in range(episodes):
            self.frames.append(rng.integers(0, 256, size=(n_frames, side, side, 3), dtype=np.uint8))
            self.states.append(np.cumsum(rng.normal(0, 0.05, size=(steps, state_dim)), axis=0))
            self.actions.append(np.cumsum(rng.normal(0, 0.05, size=(steps, action_dim)), axis=0))
        all_s = np.concatenate(self.states)
        all_a = np.concatenate(self.actions)
        self.s_mean, self.s_std = all_s.mean(0), np.maximum(all_s.std(0), 1e-6)
        self.a_mean, self.a_std = all_a.mean(0), np.maximum(all_a.std(0), 1e-6)
        self.rng = rng

    def batch(self, b):
        imgs, states, acts, masks = [], [], [], []
        for _ in range(b):
            e = int(self.rng.integers(len(self.states)))
            T = self.states[e].shape[0]
            t = int(self.rng.integers(T - 1))  # at least one valid target row
            frame = self.frames[e][t // self.frame_every]  # latest frame at or before t
            imgs.append(frame.transpose(2, 0, 1).astype(np.float32) / 127.5 - 1.0)
            states.append(((self.states[e][t] - self.s_mean) / self.s_std).astype(np.float32))
            idx = np.arange(t + 1, t + 1 + self.h)
            masks.append((idx < T).astype(np.float32))
            rows = self.actions[e][np.minimum(idx, T - 1)]
            acts.append(((rows - self.a_mean) / self.a_std).astype(np.float32))
        images = torch.from_numpy(np.stack(imgs)).unsqueeze(1)  # [B, 1, 3, 64, 64]
        state = torch.from_numpy(np.stack(states)).unsqueeze(1)  # [B, 1, 54]
        target = torch.from_numpy(np.stack(acts))  # [B, H, 27]
        mask = torch.from_numpy(np.stack(masks))  # [B, H]
        return (images, state), target, mask


# ---------------------------------------------------------------------------------------------
# Inner (proprioceptive) policy
# ---------------------------------------------------------------------------------------------


class InnerModel(nn.Module):
    def __init__(self, d=256, heads=8, ff=1024, enc=4, dec=1, history=30, horizon=30, dof=20):
        super().__init__()
        self.input_proj = nn.Linear(2 * dof, d)
        self.core = Core(d, heads, ff, enc, dec, horizon)
        self.action_head = nn.Linear(d, dof)
        self.register_buffer("pos", sinusoidal(history, d), persistent=False)

    def forward(self, obs):
        return self.action_head(self.core(self.input_proj(obs), self.pos))


class InnerData:
    """Synthetic episodes of [q, effort] rows (f64 [T, 2*dof])."""

    def __init__(self, rng, history=30, horizon=30, dof=20, episodes=10, steps=300):
        self.hist, self.h, self.dof = history, horizon, dof
        self.eps = [np.cumsum(rng.normal(0, 0.05, size=(steps, 2 * dof)), axis=0)
                    for _ in range(episodes)]
        allr = np.concatenate(self.eps)
        self.mean, self.std = allr.mean(0), np.maximum(allr.std(0), 1e-6)
        self.rng = rng

    def batch(self, b):
        obs, tgts, masks = [], [], []
        for _ in range(b):
            e = int(self.rng.integers(len(self.eps)))
            ep = self.eps[e]
            T = ep.shape[0]
            t = int(self.rng.integers(T - 1))
            win = np.maximum(np.arange(t - self.hist + 1, t + 1), 0)  # clamp: repeat row 0
            obs.append(((ep[win] - self.mean) / self.std).astype(np.float32))
            idx = np.arange(t + 1, t + 1 + self.h)
            masks.append((idx < T).astype(np.float32))
            q = ep[np.minimum(idx, T - 1), : self.dof]
            tgts.append(((q - self.mean[: self.dof]) / self.std[: self.dof]).astype(np.float32))
        return ((torch.from_numpy(np.stack(obs)),), torch.from_numpy(np.stack(tgts)),
                torch.from_numpy(np.stack(masks)))


# ---------------------------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", choices=["outer", "inner"], required=True)
    ap.add_argument("--horizon", type=int, default=100, help="outer horizon (20 or 100)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    rng = np.random.default_rng(args.seed)

    if args.model == "outer":
        model, data, batch, horizon = OuterModel(args.horizon), OuterData(rng, args.horizon), 16, args.horizon
    else:
        model, data, batch, horizon = InnerModel(), InnerData(rng), 64, 30
    model.train()
    params = [p for p in model.parameters()]
    n_params = sum(p.numel() for p in params)
    opt = torch.optim.AdamW(params, lr=1e-3, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-4)

    def step():
        inputs, target, mask = data.batch(batch)
        pred = model(*inputs)
        loss = masked_l1(pred, target, mask)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        return loss

    for _ in range(args.warmup):
        step()
    per_step = []
    t0 = time.perf_counter()
    for _ in range(args.steps):
        s = time.perf_counter()
        loss = step()
        per_step.append(time.perf_counter() - s)
    total = time.perf_counter() - t0
    last_loss = float(loss.detach())

    ms = 1000.0 * total / max(args.steps, 1)
    out = {
        "peer": "pytorch",
        "model": args.model,
        "horizon": horizon,
        "batch": batch,
        "threads": args.threads,
        "interop_threads": torch.get_num_interop_threads(),
        "steps": args.steps,
        "warmup": args.warmup,
        "params": n_params,
        "samples_per_s": batch * args.steps / total if total > 0 else math.nan,
        "ms_per_step": ms,
        "ms_per_step_median": 1000.0 * float(np.median(per_step)) if per_step else math.nan,
        "last_loss": last_loss,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"pytorch peer  model={args.model} H={horizon} batch={batch} "
              f"threads={args.threads} (interop {out['interop_threads']})")
        print(f"  params        {n_params}")
        print(f"  samples/s     {out['samples_per_s']:.1f}")
        print(f"  ms/step       {ms:.2f} (median {out['ms_per_step_median']:.2f}) "
              f"over {args.steps} steps after {args.warmup} warm-up")
        print(f"  last loss     {last_loss:.4f}")
        print(f"  torch {torch.__version__}  numpy {np.__version__}  "
              f"python {platform.python_version()}")


if __name__ == "__main__":
    main()
