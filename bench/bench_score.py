"""Benchmark: does ``anyview score`` rank successes above failures, and how fast does it score on CPU?

Not a test. Run: ``OMP_NUM_THREADS=1 python bench/bench_score.py [--episodes 20] [--frames 8] [--out DIR]``
(a few minutes on one thread, most of it ManiSkill rendering). It simulates PickCube-v1 executions
with known outcomes (``anyview data sim --mix success=0.5,failure=0.5``, the canonical camera at
128 x 128, half the executions in the train split), scores every episode with the shipped base
model (``model init --backbone tiny-base``: zero-initialised LoRA, so the base model's own
progress) through ``anyview score``, and reports

- AUROC of successes over failures of the success score (progress at the last frame, the rule of
  ``anyview score``), on the test split and on every episode;
- beside it the clock baseline (the mean training label at each frame index, the reward-model
  issue's baseline), used as a success predictor the same way: its value at the last frame index;
- the same for R1 trained ``--train-steps`` on the train split with the demo's CPU settings
  (whole clips augmented as real data: reversed, frozen, stepped back; MSE; lr 5e-4): on the
  successes only (failures masked, the paper's rule) and, with ``--failure-labels stages``, also on
  successes + failures labelled by their stage progress (``data sim --failure-labels stages``; the
  successes-only run trains on the same rendered executions through a manifest that marks the
  failures unlabelled, which is what the masked dataset holds);
- every success rule of ``anyview score`` (last frame; mean and max of the last 3 frames), each
  AUROC with its standard error (Hanley-McNeil);
- frames scored per second (model forward and frame decoding, without start-up), and the time of
  one episode of 8, 32 and 128 frames (``--lengths``) scored whole (one causal forward, as
  ``predict``) and with ``--window 4`` (one 4-frame clip per frame): how the cost grows with length.

With ``--heldout DATA --checkpoints LABEL=CHECKPOINT,... --clock-from TRAIN_DATA`` nothing is simulated
or trained: the given checkpoints score an existing dataset with known outcomes (e.g. new executions of
the demo's rig, ``data sim --split test=1``), the clock fitted on ``TRAIN_DATA``'s train-split successes.

It prints a Markdown block for bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _machine import cpu_model  # noqa: E402


def clock_baseline(train_labels: list[np.ndarray]) -> np.ndarray:
    """(T,) the mean training label at each frame index (episodes of unequal length: over those
    that reach the index)."""
    T = max(len(p) for p in train_labels)
    return np.array([np.mean([p[t] for p in train_labels if len(p) > t]) for t in range(T)])


def successes_only(data: Path, out: Path) -> Path:
    """The same rendered executions with the failures marked unlabelled (the masked dataset's
    manifest; training reads only labelled entries): episode folders linked, not copied."""
    manifest = json.loads((data / "dataset.json").read_text())
    out.mkdir(parents=True, exist_ok=True)
    for e in manifest["episodes"]:
        if not (out / e["name"]).exists():
            (out / e["name"]).symlink_to((data / e["name"]).resolve())
        if e["outcome"] == "failure":
            e["labeled"] = False
    (out / "dataset.json").write_text(json.dumps(manifest, indent=1))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lengths", default="8,32,128", help="also time one episode of each length (frames)")
    ap.add_argument("--train-steps", type=int, default=100, help="also train R1 this long on the train split (0: no)")
    ap.add_argument("--failure-labels", choices=("masked", "stages"), default="masked",
                    help="stages: simulate labelled failures and also train R1 on successes + labelled failures")
    ap.add_argument("--success-frames", type=int, default=3, help="frames the mean / max success rules read")
    ap.add_argument("--out", help="work folder (default: a temporary one)")
    ap.add_argument("--backbone", default="tiny-base",
                    help="the base model scored with zero LoRA and adapted by R1 (default the shipped tiny-base; a "
                         "base folder such as a scripts/pretrain_base.py candidate)")
    ap.add_argument("--heldout", help="score this existing dataset instead of simulating one (no training): the "
                                      "checkpoints of --checkpoints, the clock fitted on --clock-from")
    ap.add_argument("--checkpoints", default="", help="with --heldout: LABEL=CHECKPOINT,... to score")
    ap.add_argument("--clock-from", help="with --heldout: the dataset whose train-split successes fit the clock")
    args = ap.parse_args()
    if args.heldout and not (args.checkpoints and args.clock_from):
        ap.error("--heldout needs --checkpoints and --clock-from")

    import torch

    torch.set_num_threads(1)
    work = Path(args.out or tempfile.mkdtemp(prefix="bench_score_"))
    work.mkdir(parents=True, exist_ok=True)
    tag = "" if args.backbone == "tiny-base" else "_" + Path(args.backbone).name   # runs of other bases beside
    rig, data, ck, scores = work / "rig.yaml", work / "data", work / f"ck{tag}", work / f"scores{tag}"
    base_label = f"{Path(args.backbone).name} (zero LoRA)"
    t0 = time.perf_counter()
    if args.heldout:
        data, sim_s, train_s = Path(args.heldout), 0.0, {}
        checkpoints = {k: Path(v) for k, v in (c.split("=", 1) for c in args.checkpoints.split(","))}
        base_label = next(iter(checkpoints))
    else:
        data, sim_s, checkpoints, train_s = simulate_and_train(args, work, rig, data, ck, base_label, tag, t0)
    return score_and_report(args, work, data, scores, checkpoints, base_label, sim_s, train_s, ck, tag)


def simulate_and_train(args, work: Path, rig: Path, data: Path, ck: Path, base_label: str, tag: str, t0: float):
    """The simulated executions, the base's zero-LoRA checkpoint and the trained R1 arms."""
    from rigtools.cli import main as anyview

    if not rig.exists():
        assert anyview(["data", "cameras", "--kind", "canonical", "--task", "PickCube-v1", "--size-px", "128",
                        "--out", str(rig)]) == 0
    assert anyview(["data", "sim", "--task", "PickCube-v1", "--cameras", str(rig), "--episodes", str(args.episodes),
                    "--frames", str(args.frames), "--seed", str(args.seed), "--mix", "success=0.5,failure=0.5",
                    "--split", "train=0.5,val=0,test=0.5", "--failure-labels", args.failure_labels,
                    "--out", str(data)]) == 0
    sim_s = time.perf_counter() - t0
    if not ck.exists():
        assert anyview(["model", "init", "--backbone", args.backbone, "--geometry", "none", "--attention", "causal",
                        "--out", str(ck)]) == 0
    checkpoints = {base_label: ck}
    train_s = {}
    if args.train_steps:
        cfg = work / "train.yaml"     # the demo's CPU settings: whole augmented clips (reversed / frozen /
        cfg.write_text(json.dumps({"image_size": 128, "frames_per_step": args.frames, "augment": "real",
                                   "objective": "mse", "lr_lora_head": 5e-4}))   # stepped back), MSE, lr 5e-4
        arms = {"successes": successes_only(data, work / "data_successes_only")}
        if args.failure_labels == "stages":
            arms["successes + labelled failures"] = data
        for arm, arm_data in arms.items():
            run = work / f"r1_aug_{args.train_steps}_{arm.split()[0]}{'_failures' if '+' in arm else ''}{tag}"
            t = time.perf_counter()
            if not (run / "best").exists():
                assert anyview(["train", "--data", str(arm_data), "--preset", "r1", "--backbone", args.backbone,
                                "--steps", str(args.train_steps), "--config", str(cfg), "--out", str(run)]) == 0
            train_s[arm] = time.perf_counter() - t
            checkpoints[f"R1, {args.train_steps} steps, trained on {arm}"] = run / "best"
    return data, sim_s, checkpoints, train_s


def score_and_report(args, work: Path, data: Path, scores: Path, checkpoints: dict, base_label: str, sim_s: float,
                     train_s: dict, ck: Path, tag: str) -> int:
    """Every checkpoint's AUROC of successes over failures on ``data`` beside the clock's; timing."""
    import torch

    from adapter.checkpoint import load_checkpoint
    from episodes.loader import read_manifest
    from experiments.metrics import auroc, auroc_standard_error
    from experiments.score import ScoreRules, prepare_out, run_settings, score_dataset, success_rule_text, \
        success_score
    from rigtools.episode import read_episode

    entries = {e.name: e for e in read_manifest(data)}
    fit = {e.name: e for e in read_manifest(Path(args.clock_from))} if args.heldout else entries
    train = [read_episode(fit[n].path).progress for n in fit if fit[n].split == "train" and fit[n].outcome == "success"]
    clock = clock_baseline([p for p in train if p is not None])
    rules = ScoreRules()
    success_rules = [ScoreRules(success_rule=r, success_frames=args.success_frames) for r in ("last", "mean", "max")]
    rows, timing = {}, {}
    scores.mkdir(exist_ok=True)
    for label, path in checkpoints.items():
        model = load_checkpoint(path)
        torch.set_num_threads(1)                           # data sim and train set their own
        out = scores / path.parent.name if path.name == "best" else scores / path.name
        prepare_out(out, run_settings(checkpoint=path, data=data, views=None, rules=rules))
        for p in (out / "episodes").glob("*.json"):        # time every episode afresh
            p.unlink()
        t = time.perf_counter()
        results = score_dataset(model, data, out, rules=rules)
        timing[label] = (sum(len(r["progress"]) for r in results), time.perf_counter() - t)
        for subset in ("test", "all"):
            chosen = [r for r in results if subset == "all" or entries[r["episode"]].split == subset]
            clock_s = {k: [float(clock[min(len(r["progress"]), len(clock)) - 1]) for r in chosen if r["outcome"] == k]
                       for k in ("success", "failure")}
            for sr in success_rules:
                model_s = {k: [success_score(np.asarray(r["progress"]), sr) for r in chosen if r["outcome"] == k]
                           for k in ("success", "failure")}
                n_s, n_f = len(model_s["success"]), len(model_s["failure"])
                a, c = auroc(model_s["success"], model_s["failure"]), auroc(clock_s["success"], clock_s["failure"])
                rows[(label, subset, success_rule_text(sr))] = {
                    "n_success": n_s, "n_failure": n_f, "auroc_score": a, "auroc_score_se": auroc_standard_error(a, n_s, n_f),
                    "auroc_clock": c, "auroc_clock_se": auroc_standard_error(c, n_s, n_f),
                    "mean_score_success": float(np.mean(model_s["success"])),
                    "mean_score_failure": float(np.mean(model_s["failure"]))}
    n_frames, score_s = timing[base_label]
    lengths = {}                                   # cost against episode length: one episode of T frames
    if args.lengths and not args.heldout:
        from adapter.predict import predict_episode, predict_episode_windows
        from episodes.synthetic import synthetic_dataset

        model = load_checkpoint(ck)
        torch.set_num_threads(1)
        for T in (int(x) for x in args.lengths.split(",")):
            root = synthetic_dataset(work / f"len{T}", n_train=1, n_val=0, n_test=0, unlabeled_train=0,
                                     size_px=128, frames=T) if not (work / f"len{T}").exists() else work / f"len{T}"
            episode = read_episode(next(p for p in sorted(root.iterdir()) if p.is_dir()))
            predict_episode(model, episode, views=["canonical"])           # warm-up
            t = time.perf_counter()
            predict_episode(model, episode, views=["canonical"])
            whole = time.perf_counter() - t
            t = time.perf_counter()
            predict_episode_windows(model, episode, window=4, views=["canonical"])
            lengths[T] = (whole, time.perf_counter() - t)
    report = {"date": datetime.date.today().isoformat(), "cpu": cpu_model(), "threads": torch.get_num_threads(),
              "load_avg": os.getloadavg(), "episodes": len(entries), "frames": n_frames, "sim_s": sim_s,
              "train_s": train_s, "score_s": score_s, "frames_per_s": n_frames / score_s, "clock": clock.tolist(),
              "timing": {k: {"frames": f, "seconds": s_} for k, (f, s_) in timing.items()},
              "episode_length_s": lengths,
              "auroc": [dict(model=k[0], episodes=k[1], success_rule=k[2], **v) for k, v in rows.items()]}
    (work / f"bench_score{tag}.json").write_text(json.dumps(report, indent=1))
    print(f"### {report['date']}, {report['cpu']} ({torch.get_num_threads()} thread, load {report['load_avg'][0]:.1f})")
    print(f"{data}: {len(entries)} executions" if args.heldout else
          f"PickCube-v1, {len(entries)} executions x {args.frames} frames, canonical camera 128 x 128; simulation "
          f"{sim_s:.0f} s" + "".join(f", training on {k} {v:.0f} s" for k, v in train_s.items()))
    print("\n| model | episodes | success score | successes / failures | AUROC score +- SE | AUROC clock baseline "
          "+- SE | mean success score: successes / failures |")
    print("|---|---|---|---|---|---|---|")
    for (label, subset, rule), r in rows.items():
        print(f"| {label} | {subset} | {rule} | {r['n_success']} / {r['n_failure']} | {r['auroc_score']:.3f} +- "
              f"{r['auroc_score_se']:.3f} | {r['auroc_clock']:.3f} +- {r['auroc_clock_se']:.3f} | "
              f"{r['mean_score_success']:.3f} / {r['mean_score_failure']:.3f} |")
    for label, (f, s_) in timing.items():
        print(f"\n{label}: scored {f} frames in {s_:.1f} s, {f / s_:.1f} frames/s on CPU (1 thread)")
    if lengths:
        print("\n| frames in the episode (1 view, 128 x 128) | whole episode, one forward: s (frames/s) | "
              "--window 4: s (frames/s) |\n|---|---|---|")
        for T, (whole, win) in lengths.items():
            print(f"| {T} | {whole:.2f} ({T / whole:.1f}) | {win:.2f} ({T / win:.1f}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
