"""Benchmark of rigtools' hot paths: batched forward kinematics and token Plücker rays.

Run:  python bench/bench_rigtools.py

Prints machine info and Markdown tables on stdout; writes no files. This is a benchmark, not a
test: it asserts nothing about speed and only reports the numbers and verdicts against the
targets (FK >= 200,000 configurations/s and rays for 64 frames < 5 ms, on 2 CPU cores).

1. ``Robot.fk`` (pytorch-kinematics, float64) for ``panda_link8`` of the builtin Franka Panda at
   batch sizes 1,000 / 10,000 / 100,000, against a Python loop of ``Robot.fk_reference``
   (yourdfpy) over 500 configurations in the same process; plus the max abs difference of the
   two on those 500 configurations.
2. Token rays for 2 views x 32 frames at 256x256 (64 tokens per frame): (a) ``plucker_rays`` with
   directions precomputed per camera, (b) the full path including ``token_directions_cam`` per
   camera (OpenCV model, 5 distortion coefficients, 640x480 native), in float32 and float64;
   (c) for reference, ``camera_token_rays`` called once per frame (unbatched).
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import cpu_model  # noqa: E402

from rigtools.camera import Camera  # noqa: E402
from rigtools.rays import camera_token_rays, plucker_rays, token_directions_cam  # noqa: E402
from rigtools.robot import load_robot  # noqa: E402

TORCH_THREADS = 2
SEED = 0
LINK = "panda_link8"
FK_BATCHES = (1_000, 10_000, 100_000)
FK_REPEATS = 7
REF_CONFIGS = 500
REF_REPEATS = 5
FK_TARGET = 200_000.0          # configurations / s
V, T_FRAMES = 2, 32            # views x frames
IMAGE_SIZE = (256, 256)        # (height, width) model input -> 8 x 8 = 64 tokens
RAYS_TARGET_MS = 5.0
RAYS_REPEATS_HOT = 300
RAYS_REPEATS_FULL = 50
RAYS_REPEATS_LOOP = 10


def median_time(fn, repeats: int) -> tuple[float, float]:
    """(median, min) wall time in seconds of ``fn()`` over ``repeats`` calls after one warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def machine_info() -> dict[str, str]:
    import pytorch_kinematics
    import yourdfpy
    from importlib.metadata import version

    def ver(mod, dist):
        return getattr(mod, "__version__", None) or version(dist)

    return {
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "nproc": str(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()),
        "torch threads": str(torch.get_num_threads()),
        "load average at start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "pytorch_kinematics": ver(pytorch_kinematics, "pytorch_kinematics"),
        "yourdfpy": ver(yourdfpy, "yourdfpy"),
    }


# ---- 1. forward kinematics ------------------------------------------------------------------

def bench_fk() -> dict:
    robot = load_robot("builtin:franka_panda")
    lim = robot.joint_limits(LINK)
    rng = np.random.default_rng(SEED)

    def sample(n):
        return rng.uniform(lim[:, 0], lim[:, 1], size=(n, len(lim)))

    q_ref = sample(REF_CONFIGS)

    def ref_loop():
        return np.stack([robot.fk_reference(q, LINK) for q in q_ref])

    t_ref, t_ref_min = median_time(ref_loop, REF_REPEATS)
    T_ref = ref_loop()
    T_batch = robot.fk(q_ref, LINK)
    max_diff = float(np.max(np.abs(T_batch - T_ref)))

    rows = []
    for n in FK_BATCHES:
        q = sample(n)
        t_med, t_min = median_time(lambda: robot.fk(q, LINK), FK_REPEATS)
        rows.append({"n": n, "t": t_med, "t_min": t_min, "rate": n / t_med})
    return {"ref_n": REF_CONFIGS, "ref_t": t_ref, "ref_t_min": t_ref_min, "ref_rate": REF_CONFIGS / t_ref,
            "max_diff": max_diff, "rows": rows}


# ---- 2. token rays --------------------------------------------------------------------------

def random_poses(rng, shape) -> np.ndarray:
    """(*shape, 4, 4) random rigid transforms: uniform rotations, translations within 1 m."""
    quat = rng.normal(size=shape + (4,))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(quat, -1, 0)
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R.reshape(shape + (3, 3))
    T[..., :3, 3] = rng.uniform(-1.0, 1.0, size=shape + (3,))
    T[..., 3, 3] = 1.0
    return T


def bench_rays() -> dict:
    rng = np.random.default_rng(SEED)
    cams = [Camera(640, 480, "opencv",
                   np.array([[605.0 + 10 * v, 0.0, 319.5 + v], [0.0, 603.0 + 10 * v, 239.5 - v], [0.0, 0.0, 1.0]]),
                   np.array([-0.12, 0.05, 0.001, -0.0005, -0.01]))
            for v in range(V)]
    poses = random_poses(rng, (V, T_FRAMES))                                       # (V, T, 4, 4)
    n_tok = (IMAGE_SIZE[0] // 32) * (IMAGE_SIZE[1] // 32)
    d_cam64 = np.stack([token_directions_cam(c, image_size=IMAGE_SIZE) for c in cams])  # (V, N, 3)

    rows = []
    for dtype in (torch.float32, torch.float64):
        d_cam = torch.from_numpy(d_cam64).to(dtype)[:, None]                         # (V, 1, N, 3)
        T_t = torch.from_numpy(poses).to(dtype)                                      # (V, T, 4, 4)
        out = plucker_rays(d_cam, T_t)
        assert out.shape == (V, T_FRAMES, n_tok, 6) and out.dtype == dtype
        t_med, t_min = median_time(lambda: plucker_rays(d_cam, T_t), RAYS_REPEATS_HOT)
        rows.append({"path": "(a) `plucker_rays`, d_cam precomputed", "dtype": dtype, "t": t_med, "t_min": t_min})

        def full():
            d = np.stack([token_directions_cam(c, image_size=IMAGE_SIZE) for c in cams])
            return plucker_rays(torch.from_numpy(d).to(dtype)[:, None], torch.from_numpy(poses).to(dtype))

        t_med, t_min = median_time(full, RAYS_REPEATS_FULL)
        rows.append({"path": "(b) `token_directions_cam` per camera + `plucker_rays`", "dtype": dtype,
                     "t": t_med, "t_min": t_min})

    def per_frame():
        return [camera_token_rays(cams[v], poses[v, t], image_size=IMAGE_SIZE)
                for v in range(V) for t in range(T_FRAMES)]

    t_med, t_min = median_time(per_frame, RAYS_REPEATS_LOOP)
    loop = {"path": "(c) `camera_token_rays` per frame (unbatched loop)", "dtype": torch.float32,
            "t": t_med, "t_min": t_min}

    # agreement of float32 with float64 on the hot path, for the record
    r32 = plucker_rays(torch.from_numpy(d_cam64).float()[:, None], torch.from_numpy(poses).float())
    r64 = plucker_rays(torch.from_numpy(d_cam64)[:, None], torch.from_numpy(poses))
    return {"rows": rows, "loop": loop, "n_tok": n_tok,
            "f32_diff": float((r32.double() - r64).abs().max())}


# ---- report ---------------------------------------------------------------------------------

def main() -> None:
    torch.set_num_threads(TORCH_THREADS)
    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    info = machine_info()
    fk = bench_fk()
    rays = bench_rays()

    print("## rigtools: FK and rays (bench/bench_rigtools.py)\n")
    print(f"Date: {info['date']}\n")
    print("Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "date") + "\n")
    print("Command: `python bench/bench_rigtools.py`\n")

    print(f"### Forward kinematics, `{LINK}`, float64 (median of {FK_REPEATS} repeats, "
          f"baseline median of {REF_REPEATS})\n")
    print("| Path | Configurations | Median time (ms) | Min time (ms) | Configurations/s (median) "
          "| Ratio vs yourdfpy loop |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| baseline: Python loop of `Robot.fk_reference` (yourdfpy) | {fk['ref_n']:,} | "
          f"{fk['ref_t'] * 1e3:.1f} | {fk['ref_t_min'] * 1e3:.1f} | {fk['ref_rate']:,.0f} | 1.0x |")
    for r in fk["rows"]:
        print(f"| `Robot.fk` batched (pytorch-kinematics) | {r['n']:,} | {r['t'] * 1e3:.2f} | "
              f"{r['t_min'] * 1e3:.2f} | {r['rate']:,.0f} | {r['rate'] / fk['ref_rate']:,.0f}x |")
    print(f"\nAgreement: max abs difference `Robot.fk` vs `fk_reference` on the same "
          f"{fk['ref_n']} configurations: {fk['max_diff']:.1e}\n")

    print(f"### Token rays, {V} views x {T_FRAMES} frames = {V * T_FRAMES} frames, "
          f"{IMAGE_SIZE[1]}x{IMAGE_SIZE[0]} input, {rays['n_tok']} tokens/frame, "
          "OpenCV camera 640x480 with 5 distortion coefficients\n")
    print("| Path | dtype | Median (ms) | Min (ms) | Per frame (us) | Ratio vs (c) |")
    print("|---|---|---:|---:|---:|---:|")
    loop = rays["loop"]
    for r in rays["rows"] + [loop]:
        print(f"| {r['path']} | {str(r['dtype']).replace('torch.', '')} | {r['t'] * 1e3:.3f} | "
              f"{r['t_min'] * 1e3:.3f} | {r['t'] * 1e6 / (V * T_FRAMES):.1f} | {loop['t'] / r['t']:.1f}x |")
    print(f"\nRepeats: (a) {RAYS_REPEATS_HOT}, (b) {RAYS_REPEATS_FULL}, (c) {RAYS_REPEATS_LOOP}, after one "
          f"warm-up each. (c) computes in float64 and casts to float32, as `camera_token_rays` does. "
          f"Max abs difference float32 vs float64 rays (a): {rays['f32_diff']:.1e}\n")

    fk_min = min(r["rate"] for r in fk["rows"])
    fk_ok = fk_min >= FK_TARGET
    hot_max = max(r["t"] for r in rays["rows"] if r["path"].startswith("(a)")) * 1e3
    full_max = max(r["t"] for r in rays["rows"] if r["path"].startswith("(b)")) * 1e3
    print("### Verdict\n")
    print(f"- FK >= {FK_TARGET:,.0f} configurations/s on {TORCH_THREADS} cores: "
          f"{'met' if fk_ok else 'not met'} (slowest batch size {fk_min:,.0f}/s; "
          + ", ".join(f"{r['n']:,}: {r['rate']:,.0f}/s" for r in fk["rows"]) + ").")
    print(f"- Rays for {V * T_FRAMES} frames < {RAYS_TARGET_MS:g} ms: "
          f"{'met' if hot_max < RAYS_TARGET_MS else 'not met'} on the hot path (a) (worst dtype "
          f"{hot_max:.3f} ms); {'met' if full_max < RAYS_TARGET_MS else 'not met'} including "
          f"`token_directions_cam` (b) (worst dtype {full_max:.3f} ms).")
    load_end = os.getloadavg()[0]
    print(f"\n(total benchmark time {time.perf_counter() - t_start:.1f} s; 1-min load average at end "
          f"{load_end:.2f})")
    if max(load_start, load_end) > 0.5:
        print("\nNote: other processes were using the CPU (load average > 0.5); with 2 cores and 2 torch "
              "threads the medians are then pessimistic. Rerun on an idle machine for clean numbers.")


if __name__ == "__main__":
    main()
