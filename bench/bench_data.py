"""Benchmark: simulated-episode throughput on ManiSkill's CPU backend (lavapipe).

Not a test. Run: ``python bench/bench_data.py [--tasks PickCube-v1,...] [--episodes 4]`` (a few
minutes). Per task, in one process: plan ``--episodes`` success executions (state-only env), then
render 32 frames of each from two 256x256 cameras (the canonical camera and a wrist camera). The
baseline in the same process is a physics-only replay of the same executions (``set_state_dict``
without rendering), so the ratio says what rendering costs on top of the simulator. With
``LP_NUM_THREADS=1`` lavapipe renders on one core (the per-core number); without it, it may
use both.

It prints a Markdown block for bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _machine import cpu_model  # noqa: E402


def bench_task(task: str, episodes: int, frames: int) -> dict:
    import torch

    from episodes import sim
    from episodes.batteries import battery
    from rigtools.rig import Rig

    torch.set_num_threads(1)
    cams, _ = battery("canonical", wrist=True)
    spec = sim.task_spec(task)
    scams = sim.sim_cameras(Rig(cameras=cams))
    t0 = time.perf_counter()
    penv = sim.make_env(spec, cameras=None)
    renv = sim.make_env(spec, cameras=scams)
    t_make = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    plan_s, render_s, replay_s, n_frames, steps = [], [], [], 0, []
    for _ in range(episodes):
        t = time.perf_counter()
        ex = sim.plan_execution(spec, penv, kind="success", rng=rng)
        plan_s.append(time.perf_counter() - t)
        idx = sim.frame_indices(ex.n, frames)
        steps.append(ex.n)
        t = time.perf_counter()
        u = renv.unwrapped
        for i in idx:
            u.set_state_dict(ex.sim_states[int(i)])
        replay_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        sim.render_frames(renv, ex, idx, scams)
        render_s.append(time.perf_counter() - t)
        n_frames += len(idx) * len(scams)
    return {"task": task, "make_s": t_make, "plan_s": float(np.median(plan_s)), "steps": float(np.median(steps)),
            "render_fps": n_frames / sum(render_s), "replay_fps": n_frames / max(sum(replay_s), 1e-9),
            "episode_s": float(np.median(np.asarray(plan_s) + np.asarray(render_s)))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="PickCube-v1,PushCube-v1,StackCube-v1,PegInsertionSide-v1")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--frames", type=int, default=32)
    args = ap.parse_args()
    rows = [bench_task(t, args.episodes, args.frames) for t in args.tasks.split(",")]
    print(f"\n### {datetime.date.today()}, {cpu_model()}, {os.cpu_count()} cores, "
          f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')}; {args.episodes} success executions per task, "
          f"{args.frames} frames x 2 cameras at 256x256\n")
    print("| task | env build (s, once) | plan (s/episode) | control steps | rendered camera-frames/s | "
          "replay-only frames/s (baseline) | render / replay time | plan + render (s/episode) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['task']} | {r['make_s']:.1f} | {r['plan_s']:.2f} | {r['steps']:.0f} | {r['render_fps']:.1f} | "
              f"{r['replay_fps']:.0f} | {r['replay_fps'] / r['render_fps']:.0f}x | {r['episode_s']:.2f} |")


if __name__ == "__main__":
    main()
