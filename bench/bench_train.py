"""Benchmark: the trainer's steps per second and peak memory on CPU (tiny backbone), r1 and p1.

Not a test. Run: ``python bench/bench_train.py [--steps 30]`` (a few minutes). Each arm runs the
real ``anyview train`` code path (data loading, sampling, Accelerate, AdamW, logging, resume
saves every 10 steps) in a fresh subprocess on a synthetic 256x256 dataset with 32-frame clips,
5 frames per step (the paper's simulation setting); validation is pushed past the end so the
number is training only. Peak memory is the subprocess's maximum RSS. The baseline in the same
process is the r1 arm.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from _machine import cpu_model  # noqa: E402


def child(arm: str, data: str, out: str, steps: int) -> None:
    import resource

    import torch

    from experiments.presets import load_config
    from experiments.train import train

    torch.set_num_threads(2)
    cfg = load_config(arm, steps=steps, eval_every=10**9, save_every=10, val_clips=1)
    train(cfg, data=data, out=out, progress=False)
    rows = list(csv.DictReader(open(Path(out) / "log.csv")))
    t = [float(r["elapsed_s"]) for r in rows if r["loss"]]
    warm = 3  # the first steps include lazy decoding of episodes
    sps = (len(t) - warm) / (t[-1] - t[warm - 1])
    print(json.dumps({"arm": arm, "steps_per_s": sps, "s_per_step": 1 / sps,
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--child", nargs=3, metavar=("ARM", "DATA", "OUT"))
    args = ap.parse_args()
    if args.child:
        child(*args.child, args.steps)
        return
    from episodes.synthetic import synthetic_dataset

    tmp = Path(tempfile.mkdtemp())
    data = synthetic_dataset(tmp / "data", n_train=8, n_val=1, n_test=0, size_px=256, frames=32)
    res = []
    for arm in ("r1", "p1"):
        out = subprocess.run([sys.executable, __file__, "--steps", str(args.steps), "--child", arm, str(data),
                              str(tmp / arm)], capture_output=True, text=True, check=True)
        res.append(json.loads(out.stdout.strip().splitlines()[-1]))
    base = res[0]["s_per_step"]
    print(f"\n### {datetime.date.today()}, {cpu_model()}, {os.cpu_count()} cores, torch threads 2, {args.steps} steps, "
          "256x256, 5 frames per step\n")
    print("| arm | views | steps/s | s/step | vs r1 | peak RSS (MB) |")
    print("|---|---|---|---|---|---|")
    for r in res:
        views = 1 if r["arm"] == "r1" else 2
        print(f"| {r['arm']} | {views} | {r['steps_per_s']:.2f} | {r['s_per_step']:.3f} | "
              f"{r['s_per_step'] / base:.2f}x | {r['peak_rss_mb']:.0f} |")


if __name__ == "__main__":
    main()
