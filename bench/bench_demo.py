"""Benchmark: the stage budget of ``anyview demo`` (wall and CPU seconds per stage).

Not a test. Run: ``python bench/bench_demo.py [--quick] [--out /tmp/bench-demo] [--json FILE]``
(the full demo takes minutes; ``--quick`` is the CI demo). The machine's own speed is measured
in the same process before and after the demo, so runs on different machines (or on one machine
under different loads) can be compared:

- ``matmul``: 200 products of two fixed 512 x 512 float32 matrices on the threads torch uses;
- ``render``: 16 frames of one fixed 128 x 128 camera of ManiSkill's PickCube (env made once);
- ``npload``: decoding one fixed 640 x 480 PNG 50 times with OpenCV and resizing it to 128 x 128.

Each stage's wall seconds divided by the matmul load's wall seconds (the mean of before and after:
the load on a shared machine changes) gives per-stage ratios that travel between machines; the
render and PNG loads are recorded beside it for the data stage. CPU seconds are this process's user + system time plus that of its finished children
(the data stage's render workers).

It prints a Markdown block for bench/RESULTS.md and, with ``--json``, writes the numbers.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _machine import cpu_model  # noqa: E402


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its reaped children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _timed(fn) -> dict:
    w, c = time.perf_counter(), cpu_seconds()
    fn()
    return {"wall_s": round(time.perf_counter() - w, 3), "cpu_s": round(cpu_seconds() - c, 3)}


def load_matmul() -> dict:
    import torch

    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(512, 512, generator=g), torch.rand(512, 512, generator=g)

    def run():
        for _ in range(200):
            (a @ b).sum().item()

    return _timed(run)


def load_npload(tmp: Path) -> dict:
    import cv2

    rng = np.random.default_rng(0)
    img = (rng.random((480, 640, 3)) * 255).astype(np.uint8)
    path = tmp / "load.png"
    cv2.imwrite(str(path), img)

    def run():
        for _ in range(50):
            cv2.resize(cv2.imread(str(path)), (128, 128), interpolation=cv2.INTER_AREA)

    return _timed(run)


def load_render() -> dict:
    """16 renders of a fixed 128 x 128 camera (env creation excluded: it is a one-off cost)."""
    from episodes import sim
    from episodes.batteries import look_at
    from rigtools.camera import Camera
    from rigtools.rig import Rig, RigCamera

    cam = Camera(128, 128, "pinhole", [[110.0, 0, 63.5], [0, 110.0, 63.5], [0, 0, 1]])
    T = look_at(np.array([1.25, 0.35, 0.55]), np.array([0.55, 0.0, 0.12]))
    scams = sim.sim_cameras(Rig(cameras={"c": RigCamera(name="c", camera=cam, T_world_cam=T)}))
    env = sim.make_env(sim.task_spec("PickCube-v1"), cameras=scams)
    try:
        env.reset(seed=0)
        u = env.unwrapped

        def run():
            for _ in range(16):
                u.scene.update_render()
                u.get_sensor_images() if hasattr(u, "get_sensor_images") else u.get_obs()

        return _timed(run)
    finally:
        env.close()


def machine_speed(tmp: Path, *, render: bool = True) -> dict:
    out = {"matmul": load_matmul(), "npload": load_npload(tmp)}
    if render:
        out["render"] = load_render()
    return out


def run(quick: bool, out: Path, render: bool) -> dict:
    from experiments import demo

    tmp = Path(tempfile.mkdtemp(prefix="bench-demo-"))
    before = machine_speed(tmp, render=render)
    times: dict[str, dict] = {}

    class Timed(demo._Stage):
        def __enter__(self):
            self.c0 = cpu_seconds()
            self.w0 = time.perf_counter()
            return super().__enter__()

        def __exit__(self, *exc):
            times[self.name] = {"wall_s": round(time.perf_counter() - self.w0, 2),
                                "cpu_s": round(cpu_seconds() - self.c0, 2)}
            return super().__exit__(*exc)

    demo._Stage = Timed
    w0 = time.perf_counter()
    c0 = cpu_seconds()
    report = demo.run_demo(out, size=demo.QUICK if quick else demo.FULL)
    total = {"wall_s": round(time.perf_counter() - w0, 2), "cpu_s": round(cpu_seconds() - c0, 2)}
    after = machine_speed(tmp, render=render)
    ev = report["stages"].get("eval", {})
    effects = {k: ev[k]["overall"]["mae"] for k in ("p1_vs_r1_late", "p1_vs_p1_norays") if k in ev}
    effects["methods_mae"] = {k: m["mae"] for k, m in ev.get("methods", {}).items()}
    return {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="minutes"), "cpu": cpu_model(),
            "cores": os.cpu_count(), "quick": quick, "stages": times, "total": total,
            "speed_before": before, "speed_after": after, "effects": effects,
            "load_avg": os.getloadavg()}


def markdown(r: dict) -> str:
    sp = {k: (r["speed_before"][k]["wall_s"] + r["speed_after"][k]["wall_s"]) / 2 for k in r["speed_before"]}
    lines = [f"run {r['date']} ({'--quick' if r['quick'] else 'full'}; {r['cpu']}, {r['cores']} cores, "
             f"load average at the end {r['load_avg'][0]:.1f}); machine speed (wall s, mean of before/after): "
             + ", ".join(f"{k} {v:.2f}" for k, v in sp.items()), "",
             "| stage | wall s | CPU s | wall / matmul load |", "|---|---|---|---|"]
    for k, t in list(r["stages"].items()) + [("total", r["total"])]:
        lines.append(f"| {k} | {t['wall_s']:.1f} | {t['cpu_s']:.1f} | {t['wall_s'] / sp['matmul']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the CI demo (anyview demo --quick)")
    ap.add_argument("--out", default=None, help="demo folder (default: a temporary one)")
    ap.add_argument("--json", default=None, help="write the numbers here too")
    ap.add_argument("--no-render-load", action="store_true", help="skip the render calibration load")
    args = ap.parse_args()
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench-demo-out-")) / "demo"
    r = run(args.quick, out, render=not args.no_render_load)
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    print(markdown(r))


if __name__ == "__main__":
    main()
