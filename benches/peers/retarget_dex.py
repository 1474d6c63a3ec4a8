#!/usr/bin/env python3
"""dex-retargeting 0.5.0 on the recorded human sequence: the peer of nestdex's retargeting.

For each dex-retargeting config given (default: every config in ../shared/robots/retarget_configs:
vector for the Wuji, Allegro and LEAP hands, position and DexPilot for Allegro and LEAP), this
retargets every frame of
../shared/data/human_hand_right_621.csv with dex-retargeting's own SeqRetargeting, low-pass
filter off, and writes a JSON fixture per config:

  * the optimised joint names in dex-retargeting's order,
  * per frame: the solution (float32, as dex-retargeting returns it), NLopt's objective value at
    its optimum (``opt.last_optimum_value()``: dex-retargeting's loss without the smoothness term,
    which it adds to the gradient only) and the solve time (perf_counter around ``retarget``),
  * the mean and median solve time, the python/package versions and the CPU model.

The landmarks are used as the CSV holds them (already in the hand frame, as nestdex's
``retarget`` reads them); each key vector is ``landmark[task] - landmark[origin]`` (DexPilot:
dex-retargeting's own index construction).

Install (a venv keeps the system python clean):
    python3 -m venv /tmp/dexvenv
    /tmp/dexvenv/bin/pip install dex_retargeting==0.5.0 torch numpy pyyaml
Run:
    /tmp/dexvenv/bin/python benches/peers/retarget_dex.py --shared ../shared \
        --out crates/retarget/tests/fixtures/dex
"""

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def read_landmarks(path):
    rows = []
    with open(path) as f:
        header = f.readline()
        assert header.startswith("frame,"), header
        for line in f:
            cells = line.strip().split(",")
            rows.append([float(c) for c in cells[1:]])
    lm = np.array(rows, dtype=np.float64)
    assert lm.shape[1] == 63, lm.shape
    return lm.reshape(-1, 21, 3)


def run_config(config_path, urdf_dir, landmarks, threads):
    import torch
    from dex_retargeting.retargeting_config import RetargetingConfig
    from importlib.metadata import version

    torch.set_num_threads(threads)
    RetargetingConfig.set_default_urdf_dir(str(urdf_dir))
    # A negative alpha is dex-retargeting's "no filter".
    config = RetargetingConfig.load_from_file(config_path, override={"low_pass_alpha": -1})
    retargeting = config.build()
    opt = retargeting.optimizer
    indices = opt.target_link_human_indices
    kind = opt.retargeting_type
    frames = []
    times = []
    for lm in landmarks:
        if kind == "POSITION":
            ref = lm[indices, :]
        else:
            ref = lm[indices[1, :], :] - lm[indices[0, :], :]
        t0 = time.perf_counter()
        retargeting.retarget(ref)
        dt = time.perf_counter() - t0
        times.append(dt)
        q = retargeting.last_qpos
        frames.append(
            {
                # The shortest decimal that reads back as the same float32.
                "q": [float(str(v)) for v in np.asarray(q, dtype=np.float32)],
                "objective": float(opt.opt.last_optimum_value()),
                "seconds": float(f"{dt:.4g}"),
            }
        )
    return {
        "config": Path(config_path).name,
        "type": kind.lower(),
        "dex_retargeting": version("dex_retargeting"),
        "torch": torch.__version__,
        "threads": threads,
        "joint_names": list(opt.target_joint_names),
        "frames": frames,
        "mean_seconds": statistics.fmean(times),
        "median_seconds": statistics.median(times),
    }


def main():
    here = Path(__file__).resolve().parent
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--shared", default=str(here.parents[2] / "shared"))
    ap.add_argument("--configs", nargs="*", default=[
        "wuji_hand_right.yml", "allegro_hand_right.yml", "leap_hand_right.yml",
        "allegro_hand_right_position.yml", "leap_hand_right_position.yml",
        "allegro_hand_right_dexpilot.yml", "leap_hand_right_dexpilot.yml"])
    ap.add_argument("--out", help="directory for one <config>.json fixture per config")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=0, help="first N frames only (0: all)")
    args = ap.parse_args()
    shared = Path(args.shared)
    landmarks = read_landmarks(shared / "data/human_hand_right_621.csv")
    if args.frames:
        landmarks = landmarks[: args.frames]
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    for name in args.configs:
        result = run_config(shared / "robots/retarget_configs" / name, shared / "robots",
                            landmarks, args.threads)
        result["python"] = sys.version.split()[0]
        result["cpu"] = cpu_model()
        summary = {k: result[k] for k in ("config", "type", "threads", "mean_seconds",
                                          "median_seconds")}
        summary["frames"] = len(result["frames"])
        summary["mean_objective"] = statistics.fmean(f["objective"] for f in result["frames"])
        print(json.dumps(summary))
        if args.out:
            path = Path(args.out) / (Path(name).stem + ".json")
            tmp = path.with_suffix(".json.tmp")
            with open(tmp, "w") as f:
                json.dump(result, f, separators=(",", ":"))
            os.replace(tmp, path)


if __name__ == "__main__":
    main()
