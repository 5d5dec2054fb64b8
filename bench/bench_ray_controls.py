"""Benchmark: positive controls for the ray paths (experiments/controls.py), the longer version of
tests/experiments/test_controls.py.

Not a test. Each run trains a tiny random Qwen3-VL on one control task with one set of ray paths
and prints its held-out MAE against the mean predictor (what an RGB model can reach on a camera
task), the Q/K gains, the ray encoder's output norm and, with ``--perturb``, the held-out MAE
under calibration errors (4 and 30 deg, 20 and 200 mm, 20 % focal; 3 directions each).

Run (about 15-45 s per run on the loaded 2-core machine)::

    python bench/bench_ray_controls.py --tasks centre,height,focal --geometries none,patch,qk,patch+qk
    python bench/bench_ray_controls.py --tasks image,centre --geometries patch --perturb
    python bench/bench_ray_controls.py --tasks centre --geometries qk --lr-geometry 2e-3 --qk-gain-lr-scale 1,10
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PERTURBATIONS = (("rot_deg", 4.0), ("rot_deg", 30.0), ("trans_mm", 20.0), ("trans_mm", 200.0), ("focal_pct", 20.0))


def main(argv: list[str] | None = None) -> int:
    import torch

    from experiments.controls import ControlSpec, train_control

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="centre,height,focal")
    ap.add_argument("--geometries", default="none,patch,qk,patch+qk")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--lr-geometry", default="5e-3", help="comma-separated: one run per value")
    ap.add_argument("--qk-gain-lr-scale", default="", help="comma-separated (empty: the model's default)")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--perturb", action="store_true", help="evaluate under calibration errors too")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None, help="JSON of every run")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    scales = [float(x) for x in args.qk_gain_lr_scale.split(",") if x] or [None]
    runs = []
    print("| task | rays | lr_geometry | gain scale | seed | MAE | mean predictor | alpha | encoder out norm | s |"
          + (" perturbed MAE |" if args.perturb else ""))
    print("|---|---|---|---|---|---|---|---|---|---|" + ("---|" if args.perturb else ""))
    for task in args.tasks.split(","):
        for geometry in args.geometries.split(","):
            for lr in (float(x) for x in args.lr_geometry.split(",")):
                for scale in scales:
                    for seed in range(args.seeds):
                        spec = ControlSpec(task=task, geometry=geometry, steps=args.steps, lr_geometry=lr,
                                           qk_gain_lr_scale=scale, seed=seed)
                        r = train_control(spec, log_every=max(1, args.steps // 6),
                                          perturbations=PERTURBATIONS if args.perturb else ())
                        runs.append({"spec": spec.__dict__, **r})
                        alpha = ", ".join(f"{a:+.2f}" for a in r["alpha"]) or "-"
                        pert = (" " + ", ".join(f"{k} {v:.3f}" for k, v in r["perturbed"].items()) + " |"
                                if args.perturb else "")
                        print(f"| {task} | {geometry} | {lr:g} | {scale if scale is not None else 'default'} | {seed} "
                              f"| {r['mae']:.3f} | {r['mae_mean']:.3f} | {alpha} | {r['encoder_out_norm']:.2f} "
                              f"| {r['seconds']:.0f} |{pert}", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
