"""The paper's PickCube claims at small scale (tiny backbone, CPU): a documented, hours-long benchmark.

Not a test. Builds nothing itself: it needs the benchmark dataset of bench/RESULTS.md
("datasets") — training executions rendered from the training battery and the test
executions rendered from the 17-camera test battery::

    anyview data cameras --kind train --n 16 --canonical --task PickCube-v1 --out pick_train_rig.yaml
    anyview data cameras --kind test --task PickCube-v1 --out pick_battery.yaml
    anyview data sim --task PickCube-v1 --cameras pick_train_rig.yaml --episodes 600 --views-per-episode 2 \\
        --workers 2 --out pick
    anyview data sim --task PickCube-v1 --cameras pick_battery.yaml --episodes 600 --only-split test \\
        --workers 2 --out pick_battery

Optionally, for model selection on held-out cameras as in the paper (``--val-data pick_battery_val``;
without it, selection uses ``pick``'s own val split: held-out executions from the training cameras)::

    anyview data sim --task PickCube-v1 --cameras pick_battery.yaml --episodes 600 --only-split val \\
        --workers 2 --out pick_battery_val

Then::

    python bench/bench_paper_small.py --data pick --battery pick_battery --out paper_small [--steps 3000] [--backbone tiny-base] [--clips-per-step 1] [--eval-episodes 0]

Arms (all from the same base, the paper's presets with ``--steps`` scaled down): R1 and P1-single
(one view), P1 (two views, battery + canonical, block attention with self-readout), and
ablation (c) (block attention, last-view readout, no self-readout). Evaluations on the battery's
test split: R0 and R1 with one view and late fusion, P1-single with one view, P1 and (c) jointly;
paired trajectory-bootstrap 95 % intervals for P1-single vs R1 (one view), P1 vs R1 late fusion,
P1 vs (c). Writes ``OUT/table.md`` with the paper's PickCube numbers beside ours and
``OUT/timings.json`` with each stage's wall time. Resumable: a finished train or eval is skipped.

Deviations from the paper, all flags: learning rates 5e-4 (LoRA + head) / 2e-3 (geometry) as in
``anyview demo`` (the paper's 2e-5 / 3e-4 are for 12k-24k steps on the 4B model; a few thousand CPU
steps on the tiny model barely move at those rates); images at 128 px instead of 256;
``--eval-episodes`` evaluates only the first N test executions (kinds are shuffled over indices, so
the prefix is a random subset; every method sees the same executions, so the comparisons stay
paired).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

PAPER = {  # PickCube, Table I (MAE / tau_a per group) and Sec. IV-B / Table III
    "R0 (1 view)": {"seen-azimuth": (.2024, .5706), "edge-azimuth": (.2038, .4764), "far-azimuth": (.1939, .5552),
                    "changed-fov": (.2159, .4832)},
    "R0 (2 views, avg.)": {"seen-azimuth": (.1946, .6419), "edge-azimuth": (.1946, .5989),
                           "far-azimuth": (.1902, .6406), "changed-fov": (.2014, .5985)},
    "R1 (1 view)": {"seen-azimuth": (.1071, .8228), "edge-azimuth": (.1061, .7825), "far-azimuth": (.0989, .8012),
                    "changed-fov": (.1166, .7913)},
    "R1 (2 views, avg.)": {"seen-azimuth": (.1066, .8372), "edge-azimuth": (.1053, .8250),
                           "far-azimuth": (.1014, .8313), "changed-fov": (.1112, .8241)},
    "P1-single (1 view)": {"changed-fov": (.0918, .8188)},
    "P1 (2 views)": {"seen-azimuth": (.0334, .8797), "edge-azimuth": (.0343, .8743), "far-azimuth": (.0335, .8758),
                     "changed-fov": (.0370, .8774)},
    "abl-c (2 views)": {"far-azimuth": (.0337, .863)},
}
GROUPS = ("seen-azimuth", "edge-azimuth", "far-azimuth", "changed-fov")


def anyview(*argv: str) -> None:
    cmd = [sys.executable, "-m", "rigtools.cli", *argv]
    print("$ anyview " + " ".join(argv), flush=True)
    subprocess.run(cmd, check=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--battery", required=True)
    ap.add_argument("--val-data", default=None,
                    help="validation data (default: --data's own val split, executions held out, training cameras)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=3000, help="steps of the one-view arms; joint arms get 2x")
    ap.add_argument("--backbone", default="tiny-base")
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--lr-lora-head", type=float, default=5e-4)
    ap.add_argument("--lr-geometry", type=float, default=2e-3)
    ap.add_argument("--clips-per-step", type=int, default=1)
    ap.add_argument("--frames-per-step", type=int, default=None, help="frames drawn per clip and step (default: the preset's 5)")
    ap.add_argument("--augment", choices=("none", "real"), default="none", help="training-clip augmentations")
    ap.add_argument("--objective", choices=("paper", "mse"), default="paper")
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--val-clips", type=int, default=60)
    ap.add_argument("--eval-episodes", type=int, default=0, help="first N test executions (0: all)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = out / "train.yaml"
    cfg.write_text(f"image_size: {args.image_size}\neval_every: {args.eval_every}\nsave_every: 100\n"
                   f"val_clips: {args.val_clips}\nlr_lora_head: {args.lr_lora_head}\nlr_geometry: {args.lr_geometry}\n"
                   f"clips_per_step: {args.clips_per_step}\naugment: {args.augment}\nobjective: {args.objective}\n"
                   + (f"frames_per_step: {args.frames_per_step}\n" if args.frames_per_step else ""))
    timings_path = out / "timings.json"
    timings = json.loads(timings_path.read_text()) if timings_path.is_file() else {}

    def timed(key: str, *argv: str) -> None:
        t0 = time.time()
        anyview(*argv)
        timings[key] = round(time.time() - t0, 1)
        timings_path.write_text(json.dumps(timings, indent=1))
    arms = {"r0": 0, "r1": args.steps, "p1-single": args.steps, "p1": 2 * args.steps, "abl-c": 2 * args.steps}
    for arm, steps in arms.items():
        run = out / "runs" / arm
        if (run / "last" / "state.json").is_file() and json.loads((run / "last" / "state.json").read_text())["step"] >= steps:
            continue
        argv = ["train", "--data", args.data, "--val-data", args.val_data or args.data, "--preset", arm, "--backbone",
                args.backbone, "--steps", str(steps), "--config", str(cfg), "--out", str(run)]
        if (run / "config.json").is_file():
            argv.append("--resume")
        timed(f"train {arm}", *argv)
    evals = {"R0 (1 view)": ("r0", ["--views", "1"]), "R0 (2 views, avg.)": ("r0", ["--views", "2", "--fusion", "late"]),
             "R1 (1 view)": ("r1", ["--views", "1"]), "R1 (2 views, avg.)": ("r1", ["--views", "2", "--fusion", "late"]),
             "P1-single (1 view)": ("p1-single", ["--views", "1"]), "P1 (2 views)": ("p1", []),
             "abl-c (2 views)": ("abl-c", [])}
    paths = {}
    for label, (arm, extra) in evals.items():
        path = out / "eval" / (label.split()[0].lower() + ("_late" if "avg" in label else "") + ".json")
        path.parent.mkdir(exist_ok=True)
        if not path.is_file():
            timed(f"eval {label}", "eval", "--checkpoint", str(out / "runs" / arm / "best"), "--data", args.battery,
                  "--name", label, "--max-episodes", str(args.eval_episodes), "--out", str(path), *extra)
        paths[label] = path
    pairs = {"P1-single vs R1 (1 view)": ("P1-single (1 view)", "R1 (1 view)"),
             "P1 vs R1 late fusion": ("P1 (2 views)", "R1 (2 views, avg.)"),
             "P1 vs abl-c (self-readout)": ("P1 (2 views)", "abl-c (2 views)")}
    cmps = {}
    for name, (a, b) in pairs.items():
        path = out / "eval" / (name.replace(" ", "_").replace("(", "").replace(")", "") + ".json")
        if not path.is_file():
            anyview("compare", "--a", str(paths[a]), "--b", str(paths[b]), "--out", str(path))
        cmps[name] = json.loads(path.read_text())
    metrics = {k: json.loads(p.read_text()) for k, p in paths.items()}
    lines = ["| method | " + " | ".join(GROUPS) + " |", "|---" * (len(GROUPS) + 1) + "|"]
    for label, m in metrics.items():
        cells = []
        for g in GROUPS:
            ours = m["groups"].get(g)
            paper = PAPER.get(label, {}).get(g)
            o = "-" if ours is None else f"{ours['mae']:.4f} / {ours['tau_a']:.3f}"
            p = "" if paper is None else f" (paper {paper[0]:.4f} / {paper[1]:.3f})"
            cells.append(o + p)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| comparison (a - b) | group | MAE diff [95 %] | tau_a diff [95 %] |", "|---|---|---|---|"]
    for name, c in cmps.items():
        for g, r in [("all", c["overall"])] + sorted(c["groups"].items()):
            if "mae" in r and "tau_a" in r:
                lines.append(f"| {name} | {g} | {r['mae']['diff']:+.4f} [{r['mae']['low']:+.4f}, {r['mae']['high']:+.4f}]"
                             f" | {r['tau_a']['diff']:+.4f} [{r['tau_a']['low']:+.4f}, {r['tau_a']['high']:+.4f}] |")
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
