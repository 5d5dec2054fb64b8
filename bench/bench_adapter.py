"""Benchmark: forward+backward time and peak memory of the tiny AnyviewMeter on CPU.

Not a test. Run: ``python bench/bench_adapter.py`` (about 2 minutes). For each arm (r1: RGB
LoRA one view; p1: patch + Q/K rays, two views, block attention with self-readout) it times a
training step (forward, loss, backward, AdamW step) on one clip of T frames and reports the
peak resident memory of a fresh subprocess; the baseline in the same process is the r1 arm.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ARMS = {
    "r1": dict(geometry="none", attention="causal", views=1),
    "p1": dict(geometry="patch+qk", attention="block+self-readout", views=2),
}


def one_arm(name: str, frames: int, steps: int) -> dict:
    import torch

    from adapter.loss import progress_loss
    from adapter.model import AdapterConfig, AnyviewMeter

    torch.set_num_threads(2)
    arm = ARMS[name]
    model = AnyviewMeter(AdapterConfig(geometry=arm["geometry"], attention=arm["attention"]))
    model.train()
    opt = torch.optim.AdamW(model.parameter_groups(), weight_decay=0.01)
    V = arm["views"]
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, frames, V, 3, 256, 256, generator=g)
    rays = torch.randn(1, frames, V, 64, 6, generator=g)
    y = torch.linspace(0, 1, frames)[None]
    times = []
    for k in range(steps + 1):
        t0 = time.perf_counter()
        out = model(x, [[1, 2, 3, 4, 5, 6, 7, 8]], rays if arm["geometry"] != "none" else None)
        loss = progress_loss(out["readout_probs"], out["progress"], y, torch.ones_like(y, dtype=torch.bool),
                             model.centres)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], 1.0)
        opt.step()
        if k:                                  # first step warms up
            times.append(time.perf_counter() - t0)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"arm": name, "frames": frames, "views": V, "tokens": frames * V * 67 + 8,
            "step_s_median": sorted(times)[len(times) // 2], "steps_per_s": 1 / sorted(times)[len(times) // 2],
            "peak_rss_mb": peak_mb, **model.parameter_counts()}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--arm":
        print(json.dumps(one_arm(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))))
        return
    frames, steps = 5, 4                       # the paper samples 5 frames per step in simulation
    rows = []
    for name in ARMS:
        out = subprocess.run([sys.executable, __file__, "--arm", name, str(frames), str(steps)], check=True,
                             capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "2"})
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    import torch
    print(f"date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {platform.platform()}; nproc {os.cpu_count()}; "
          f"torch {torch.__version__}; load {os.getloadavg()}")
    print("| arm | views x frames | tokens | step (s, median) | steps/s | ratio vs r1 | peak RSS (MB) | trainable |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    base = rows[0]["step_s_median"]
    for r in rows:
        print(f"| {r['arm']} | {r['views']} x {r['frames']} | {r['tokens']} | {r['step_s_median']:.2f} | "
              f"{r['steps_per_s']:.2f} | {r['step_s_median'] / base:.2f} | {r['peak_rss_mb']:.0f} | {r['trainable']:,} |")


if __name__ == "__main__":
    main()
