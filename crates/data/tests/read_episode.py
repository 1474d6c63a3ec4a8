"""Read a NestDex episode file with nothing but the `safetensors` package (and numpy).

Usage: python3 read_episode.py DATASET_DIR/episode_000000.safetensors

`cargo test -p nestdex-data` runs this script when python3 with safetensors and numpy is
installed (`pip install safetensors numpy`) and skips it otherwise. See docs/data-format.md.
"""

import json
import sys

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file


def main(path):
    tensors = load_file(path)  # dict: tensor name -> numpy array
    with safe_open(path, framework="np") as f:
        meta = f.metadata() or {}  # the string __metadata__

    assert meta.get("nestdex.schema_version") == "1", meta
    for name in sorted(tensors):
        arr = tensors[name]
        print(f"{name} {arr.dtype} {arr.shape}")
    for key in sorted(meta):
        print(f"meta {key} = {meta[key]}")

    time = tensors["time"]  # float64 [T], seconds
    T = time.shape[0]
    assert np.all(np.diff(time) > 0)
    success = {"true": True, "false": False}.get(meta.get("nestdex.success"))
    print(f"T = {T}, success = {success}")

    # Per pair k: pair{k}/hand_q [T, 20], pair{k}/hand_command (after guards) [T, 20], ...
    k = 0
    while f"pair{k}/hand_q" in tensors:
        if f"pair{k}/hand_command" in tensors:
            row = np.round(tensors[f"pair{k}/hand_command"][2], 6).tolist()
            print(f"pair{k}/hand_command[2] = {row}")
        k += 1

    # Cameras: the latest frame at or before control step t.
    for name in sorted(tensors):
        if name.startswith("camera/") and name.endswith("/steps"):
            cam = name[len("camera/") : -len("/steps")]
            steps = tensors[name]
            images = tensors[f"camera/{cam}/images"]  # uint8 [N, H, W, 3]
            t = T - 1
            i = np.searchsorted(steps, t, side="right") - 1
            if i >= 0:
                print(f"camera {cam}: frame {i} (step {steps[i]}) for t = {t}, shape {images[i].shape}")

    # Events: parallel arrays; codes >= 1000 index the "nestdex.event_kinds" table.
    builtin = ["forward", "backward", "hold", "at_start", "at_end", "reselect", "waiting",
               "guard_clamp", "watchdog", "fault", "operator_stop", "success_label"]
    other = json.loads(meta.get("nestdex.event_kinds", "[]"))
    if "events/kind" in tensors:
        for step, pair, kind, value in zip(tensors["events/step"], tensors["events/pair"],
                                           tensors["events/kind"], tensors["events/value"]):
            label = builtin[kind] if kind < 1000 else other[kind - 1000]
            print(f"event step {step} pair {pair} {label} {value}")


if __name__ == "__main__":
    main(sys.argv[1])
