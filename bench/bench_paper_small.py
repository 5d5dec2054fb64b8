"""The paper's PickCube claims at small scale (tiny backbone, CPU), several training seeds per arm.

Not a test: an hours-long benchmark whose results go in bench/RESULTS.md. It needs a training
dataset rendered from a training battery and the test executions rendered from the 17-camera test
battery (bench/RESULTS.md, "datasets"; at the model's 128 px input)::

    anyview data cameras --kind train --n 16 --canonical --task PickCube-v1 --size-px 128 --out pick_train_rig.yaml
    anyview data cameras --kind test --task PickCube-v1 --size-px 128 --out pick_battery.yaml
    anyview data sim --task PickCube-v1 --cameras pick_train_rig.yaml --episodes 200 --frames 16 \\
        --views-per-episode 2 --workers 2 --out pick
    anyview data sim --task PickCube-v1 --cameras pick_battery.yaml --episodes 200 --frames 16 \\
        --only-split test --workers 2 --out pick_battery

Then::

    python bench/bench_paper_small.py --data pick --battery pick_battery --out paper_small \\
        [--steps 400] [--seeds 3] [--ray-offset-scale 0.1] [--arms r1,p1-single,p1,rays-none,rays-patch,rays-qk] [--eval-episodes 0]

Arms (all from the same base, the paper's presets with ``--steps`` scaled down; joint arms get
twice the steps, as in the paper): R1 and P1-single (one view), P1 (= Table IV's patch + Q/K),
the Table IV arms rays-none / rays-patch / rays-qk (all under block attention with the
self-readout mask, two views: a battery camera and the canonical one), optionally abl-c. Every arm
is trained with seeds 0..S-1 (seed s: the same clips and initialisation for every arm), as parallel
one-thread processes. Evaluations on the battery's test split; comparisons are paired bootstraps
over test executions and seeds (``anyview compare`` with one file per seed), P1, R1 and R1 late
fusion also against the clock baseline (fitted on ``--data``'s training split, scored on the same
battery clips; eval's default test mix: normal, reversed, frozen, recovery, shuffled). Writes
``OUT/table.md`` (per group: mean over seeds and the seeds' spread, the paper's numbers beside,
with constant and clock baseline rows; then per test clip type),
``OUT/comparisons.json``, ``OUT/geometry_norms.md`` (how far the zero-initialised ray encoder
output and the Q/K gains moved, by step, from the runs' log.csv) and ``OUT/timings.json``.
Resumable: a finished training or evaluation is skipped.

Deviations from the paper, all flags: 16-frame executions (paper 32), a few hundred steps (paper
12k / 24k), learning rates 5e-4 (LoRA + head) / 5e-3 (geometry) as in ``anyview demo``, whole
augmented clips with the MSE objective (what a few hundred CPU steps learn from; bench/RESULTS.md),
128 px images (paper 256), model selection on the training cameras' held-out executions.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAPER = {  # PickCube, Table I (MAE / tau_a per group), Sec. IV-B and Table IV (far-azimuth; mean of groups)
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
                     "changed-fov": (.0370, .8774), "mean": (.0346, .877)},
    "rays-none (2 views)": {"far-azimuth": (.0371, .891), "mean": (.0392, .889)},
    "rays-patch (2 views)": {"far-azimuth": (.0403, .864), "mean": (.0410, .867)},
    "rays-qk (2 views)": {"far-azimuth": (.0354, .892), "mean": (.0376, .890)},
    "abl-c (2 views)": {"far-azimuth": (.0337, .863)},
}
GROUPS = ("seen-azimuth", "edge-azimuth", "far-azimuth", "changed-fov")
JOINT = {"p1", "rays-none", "rays-patch", "rays-qk", "abl-c"}
LABELS = {"r1": "R1 (1 view)", "p1-single": "P1-single (1 view)", "p1": "P1 (2 views)",
          "rays-none": "rays-none (2 views)", "rays-patch": "rays-patch (2 views)", "rays-qk": "rays-qk (2 views)",
          "abl-c": "abl-c (2 views)"}
# (name, a, b): the paper's claims and Table IV, a - b
PAIRS = (("P1-single vs R1 (1 view)", "P1-single (1 view)", "R1 (1 view)"),
         ("P1 vs R1 late fusion", "P1 (2 views)", "R1 (2 views, avg.)"),
         ("patch+qk (P1) vs no rays", "P1 (2 views)", "rays-none (2 views)"),
         ("patch vs no rays", "rays-patch (2 views)", "rays-none (2 views)"),
         ("qk vs no rays", "rays-qk (2 views)", "rays-none (2 views)"),
         ("P1 vs abl-c (self-readout)", "P1 (2 views)", "abl-c (2 views)"),
         # the image-free clock baseline (read from each seed's METRICS.json: the same clips)
         ("P1 vs clock", "P1 (2 views)", "baseline:clock"), ("R1 vs clock", "R1 (1 view)", "baseline:clock"),
         ("R1 late fusion vs clock", "R1 (2 views, avg.)", "baseline:clock"))
BASELINE_ROWS = {"constant": "constant (training median)", "clock": "clock (mean training label per frame index)"}


def anyview(*argv: str) -> None:
    print("$ anyview " + " ".join(argv), flush=True)
    subprocess.run([sys.executable, "-m", "rigtools.cli", *argv], check=True)


def finished(run: Path, steps: int) -> bool:
    state = run / "last" / "state.json"
    return state.is_file() and json.loads(state.read_text())["step"] >= steps


def mean_sd(xs: list[float]) -> tuple[float, float]:
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else float("nan"))


def main() -> None:
    from experiments.demo import run_parallel

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--battery", required=True)
    ap.add_argument("--val-data", default=None,
                    help="validation data (default: --data's own val split, executions held out, training cameras)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=400, help="steps of the one-view arms; joint arms get 2x")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds per arm (0..S-1)")
    ap.add_argument("--arms", default="r1,p1-single,p1,rays-none,rays-patch,rays-qk")
    ap.add_argument("--backbone", default="tiny-base")
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--lr-lora-head", type=float, default=5e-4)
    ap.add_argument("--lr-geometry", type=float, default=5e-3)
    ap.add_argument("--frames-per-step", type=int, default=16, help="frames of each training clip")
    ap.add_argument("--augment", choices=("none", "real"), default="real", help="training-clip augmentations")
    ap.add_argument("--objective", choices=("paper", "mse"), default="mse")
    ap.add_argument("--ray-offset-scale", type=float, default=0.1,
                    help="AdapterConfig.ray_offset_scale of every arm (0.1: what anyview demo trains with; 1: v3's runs)")
    ap.add_argument("--eval-every", type=int, default=100)
    ap.add_argument("--val-clips", type=int, default=60)
    ap.add_argument("--eval-episodes", type=int, default=0, help="first N test executions (0: all)")
    ap.add_argument("--slots", type=int, default=2, help="parallel one-thread processes")
    args = ap.parse_args()
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    arms = [a for a in args.arms.split(",") if a]
    unknown = [a for a in arms if a not in LABELS]
    if unknown:
        sys.exit(f"--arms: unknown arm {unknown[0]} (known: {', '.join(LABELS)})")
    seeds = list(range(args.seeds))
    timings_path = out / "timings.json"
    timings = json.loads(timings_path.read_text()) if timings_path.is_file() else {}

    def save_timings() -> None:
        timings_path.write_text(json.dumps(timings, indent=1))

    # -- training: every arm x seed, longest first, as parallel one-thread processes
    jobs = []
    for seed in seeds:
        cfg = out / f"train_s{seed}.yaml"
        cfg.write_text(f"image_size: {args.image_size}\neval_every: {args.eval_every}\nsave_every: 100\n"
                       f"val_clips: {args.val_clips}\nlr_lora_head: {args.lr_lora_head}\n"
                       f"lr_geometry: {args.lr_geometry}\nclips_per_step: 1\naugment: {args.augment}\n"
                       f"objective: {args.objective}\nframes_per_step: {args.frames_per_step}\nseed: {seed}\n"
                       f"ray_offset_scale: {args.ray_offset_scale}\n")
        for arm in arms:
            steps = args.steps * (2 if arm in JOINT else 1)
            run = out / "runs" / arm / f"s{seed}"
            if finished(run, steps):
                continue
            argv = ["train", "--data", args.data, "--val-data", args.val_data or args.data, "--preset", arm,
                    "--backbone", args.backbone, "--steps", str(steps), "--config", str(cfg), "--out", str(run)]
            if (run / "config.json").is_file():
                argv.append("--resume")
            jobs.append((steps, f"train_{arm}_s{seed}", argv))
    if jobs:
        t0 = time.time()
        run_parallel([(n, a) for _, n, a in sorted(jobs, key=lambda j: -j[0])], logs=out / "logs", slots=args.slots)
        timings[f"train ({len(jobs)} runs, {args.slots} slots)"] = round(time.time() - t0, 1)
        save_timings()
    r0 = out / "runs" / "r0"
    if not (r0 / "best").is_dir():
        anyview("train", "--data", args.data, "--preset", "r0", "--backbone", args.backbone, "--steps", "0",
                "--config", str(out / "train_s0.yaml"), "--out", str(r0))

    # -- evaluation: per method and seed (R0 has no seed), parallel as well
    methods = {"R0 (1 view)": ("r0", ["--views", "1"]), "R0 (2 views, avg.)": ("r0", ["--views", "2", "--fusion", "late"])}
    for arm in arms:
        methods[LABELS[arm]] = (arm, [])
        if arm == "r1":
            methods["R1 (1 view)"] = ("r1", ["--views", "1"])
            methods["R1 (2 views, avg.)"] = ("r1", ["--views", "2", "--fusion", "late"])
    paths: dict[str, list[Path]] = {}
    ejobs = []
    for label, (arm, extra) in methods.items():
        slug = label.split()[0].lower() + ("_late" if "avg" in label else "")
        arm_seeds = [None] if arm == "r0" else seeds
        paths[label] = []
        for seed in arm_seeds:
            ckpt = r0 / "best" if seed is None else out / "runs" / arm / f"s{seed}" / "best"
            path = out / "eval" / (f"{slug}.json" if seed is None else f"{slug}_s{seed}.json")
            paths[label].append(path)
            if not path.is_file():
                ejobs.append((f"eval_{path.stem}", ["eval", "--checkpoint", str(ckpt), "--data", args.battery,
                                                    "--baseline-data", args.data,   # the battery has no train split
                                                    "--name", label, "--max-episodes", str(args.eval_episodes),
                                                    "--out", str(path), *extra]))
    (out / "eval").mkdir(exist_ok=True)
    if ejobs:
        t0 = time.time()
        run_parallel(ejobs, logs=out / "logs", slots=args.slots)
        timings[f"eval ({len(ejobs)} runs, {args.slots} slots)"] = round(time.time() - t0, 1)
        save_timings()
    for label in list(paths):
        if len(paths[label]) == 1 and label.startswith("R0"):
            paths[label] = paths[label] * len(seeds)   # R0 is not trained: the same predictions for every seed

    # -- comparisons over executions and seeds
    cmps = {}
    for name, a, b in PAIRS:
        if a not in paths or (b not in paths and not b.startswith("baseline:")):
            continue
        path = out / "eval" / ("cmp_" + name.replace(" ", "_").replace("(", "").replace(")", "").replace("+", "")
                               + ".json")
        if not path.is_file():
            anyview("compare", "--a", *map(str, paths[a]), "--b", *map(str, paths.get(b, [b])), "--out", str(path))
        cmps[name] = json.loads(path.read_text())
    (out / "comparisons.json").write_text(json.dumps(cmps, indent=1))

    # -- tables
    metrics = {k: [json.loads(p.read_text()) for p in ps] for k, ps in paths.items()}
    # baseline rows: scored on the clips of one method (every method's clips show the same test
    # executions and clip types, and a baseline predicts the same for every camera)
    source = "P1 (2 views)" if "P1 (2 views)" in metrics else next(iter(metrics))
    for name, row in BASELINE_ROWS.items():
        if all(name in m.get("baselines", {}) for m in metrics[source]):
            metrics[row] = [metrics[source][0]["baselines"][name]]
    lines = [f"Mean over {len(seeds)} seeds (seed sd in brackets after the MAE); paper's PickCube numbers beside.", "",
             "| method | " + " | ".join(GROUPS) + " | mean of groups |", "|---" * (len(GROUPS) + 2) + "|"]
    for label, ms in metrics.items():
        cells = []
        for g in GROUPS + ("mean",):
            if g == "mean":
                per = [[m["groups"][x]["mae"] for x in GROUPS if x in m["groups"]] for m in ms]
                tper = [[m["groups"][x]["tau_a"] for x in GROUPS if x in m["groups"]] for m in ms]
                maes = [statistics.fmean(p) for p in per if p]
                taus = [statistics.fmean(p) for p in tper if p]
            else:
                maes = [m["groups"][g]["mae"] for m in ms if g in m["groups"]]
                taus = [m["groups"][g]["tau_a"] for m in ms if g in m["groups"]]
            paper = PAPER.get(label, {}).get(g)
            p = "" if paper is None else f" (paper {paper[0]:.4f} / {paper[1]:.3f})"
            if not maes:
                cells.append("-" + p)
                continue
            (mu, sd), (tmu, _) = mean_sd(maes), mean_sd(taus)
            sd_s = "" if label.startswith("R0") or math.isnan(sd) else f" [{sd:.4f}]"
            cells.append(f"{mu:.4f}{sd_s} / {tmu:.3f}{p}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    types = [t for t in ("normal", "reversed", "frozen", "recovery", "shuffled")
             if any(t in m.get("clip_types", {}) for ms in metrics.values() for m in ms)]
    lines += ["", "Per test clip type (MAE / tau_a, mean over seeds; the battery's test split):", "",
              "| method | " + " | ".join(types) + " |", "|---" * (len(types) + 1) + "|"]
    for label, ms in metrics.items():
        cells = []
        for t in types:
            got = [m["clip_types"][t] for m in ms if t in m.get("clip_types", {})]
            cells.append("-" if not got else f"{statistics.fmean(x['mae'] for x in got):.4f} / "
                                             f"{statistics.fmean(x['tau_a'] for x in got):.3f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| comparison (a - b) | group or clip type | MAE diff [95 %] | per seed | tau_a diff [95 %] |",
              "|---|---|---|---|---|"]
    for name, c in cmps.items():
        for g, r in [("all", c["overall"])] + sorted(c["groups"].items()) + sorted(c.get("clip_types", {}).items()):
            if "mae" in r and "tau_a" in r:
                per = ", ".join(f"{x:+.4f}" for x in r["mae"].get("per_seed", [r["mae"]["diff"]]))
                lines.append(f"| {name} | {g} | {r['mae']['diff']:+.4f} [{r['mae']['low']:+.4f}, {r['mae']['high']:+.4f}]"
                             f" | {per} | {r['tau_a']['diff']:+.4f} [{r['tau_a']['low']:+.4f}, {r['tau_a']['high']:+.4f}] |")
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    print(text)
    norms = geometry_norm_table(out, arms, seeds)
    (out / "geometry_norms.md").write_text(norms)
    print(norms)


def geometry_norm_table(out: Path, arms: list[str], seeds: list[int]) -> str:
    """Per arm and validation step: mean over seeds of the ray encoder's output-layer norm and of
    |alpha| of the Q/K adapters (both 0 at initialisation), with validation MAE."""
    lines = ["| arm | step | val MAE | patch_out_norm | qk_alpha_abs |", "|---|---:|---:|---:|---:|"]
    for arm in arms:
        rows: dict[int, list[dict]] = {}
        for seed in seeds:
            log = out / "runs" / arm / f"s{seed}" / "log.csv"
            if not log.is_file():
                continue
            with open(log, newline="") as f:
                for r in csv.DictReader(f):
                    if r.get("val_mae"):
                        rows.setdefault(int(r["step"]), []).append(r)

        def avg(rs, k):
            xs = [float(r[k]) for r in rs if r.get(k) not in (None, "", "nan")]
            return "-" if not xs else f"{statistics.fmean(xs):.4f}"
        for step in sorted(rows):
            rs = rows[step]
            lines.append(f"| {arm} | {step} | {avg(rs, 'val_mae')} | {avg(rs, 'patch_out_norm')} | {avg(rs, 'qk_alpha_abs')} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
