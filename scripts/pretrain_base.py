"""Pretrain the shipped base reward model ``tiny-base`` (adapter/data/tiny-base/).

It plays the role Robometer-4B plays in the paper: a general progress model that LoRA then
adapts to one task and rig. Same code path as the 4B (a Qwen3-VL from ``adapter.backbone``,
Robometer's progress head), at the tiny size, trained fully (backbone and head) on CPU on
simulated tasks and cameras that differ from the demo's: PushCube-v1 and StackCube-v1 (the demo
adapts to PickCube-v1), seen by a training battery drawn with seed 100 (the demo's rig is its own
calibrated pair of cameras). Clips are reversed, frozen or stepped back at random (labels follow
the frames) so that it learns progress from content rather than from frame position.

Run (documented in README; about 30 minutes on 2 cores, 11 of them training)::

    python scripts/pretrain_base.py --work /tmp/base-work --episodes 160 --steps 3000

It writes ``adapter/data/tiny-base/`` (config.json, model.safetensors in bf16,
progress_head.safetensors, anyview_base.json with the token ids, the recipe and its validation
metrics). Re-running with the same arguments resumes the data generation.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TASKS = ("PushCube-v1", "StackCube-v1")
IMAGE_SIZE = 128


def make_data(work: Path, episodes: int, frames: int, workers: int) -> list[Path]:
    from episodes.batteries import battery, battery_to_yaml
    from episodes.sim import SimSettings, generate
    from rigtools.rig import rig_from_dict

    import yaml

    out = []
    for task in TASKS:
        cams, groups = battery("train", task=task, n=12, seed=100, config=_small_battery())
        text = battery_to_yaml(cams, groups)
        rig_path = work / f"{task}-rig.yaml"
        if not rig_path.exists():
            rig_path.write_text(text)
        rig = rig_from_dict(yaml.safe_load(rig_path.read_text()), source=rig_path)
        settings = SimSettings(task=task, episodes=episodes, frames=frames, seed=100, views_per_episode=2,
                               split=(0.9, 0.1, 0.0))
        generate(settings, rig=rig, rig_text=rig_path.read_text(), out=work / task, workers=workers,
                 groups={c: g for g, names in groups.items() for c in names})
        out.append(work / task)
    return out


def _small_battery():
    from episodes.batteries import BatteryConfig
    return BatteryConfig(size_px=IMAGE_SIZE)


def pretrain(datasets: list[Path], *, steps: int, lr: float, seed: int, frames_per_step: int = 8,
             clips_per_step: int = 1, freeze_vision: bool = False, backbone_lr_scale: float = 1.0) -> tuple[object, dict]:
    import torch
    from accelerate import Accelerator

    from adapter.loss import bin_weights
    from adapter.model import AdapterConfig, AnyviewMeter
    from adapter.predict import encode_prompt
    from episodes.loader import DatasetStore
    from rigtools.episode import read_episode
    from experiments.evaluate import EvalSpec, evaluate
    from experiments.presets import load_config
    from experiments.train import ClipSampler, optimisation_step

    torch.set_num_threads(2)
    torch.manual_seed(seed)
    cfg = load_config("r1", steps=steps, image_size=IMAGE_SIZE, frames_per_step=frames_per_step, augment="real",
                      seed=seed)
    model = AnyviewMeter(AdapterConfig(backbone="tiny", use_lora=False, image_size=IMAGE_SIZE, seed=seed))
    for p in model.backbone.parameters():   # full pretraining: backbone and head
        p.requires_grad = True
    if freeze_vision:  # keep the random vision tower's features (a probe reads progress from them)
        for p in model.backbone.visual.parameters():
            p.requires_grad = False
    acc = Accelerator(cpu=True)
    backbone = [p for p in model.backbone.parameters() if p.requires_grad]
    rest = [p for n, p in model.named_parameters() if p.requires_grad and not n.startswith("backbone.")]
    groups = [{"params": rest, "lr": lr}] + ([{"params": backbone, "lr": lr * backbone_lr_scale}] if backbone else [])
    opt = torch.optim.AdamW(groups, lr=lr, weight_decay=0.01)
    model, opt = acc.prepare(model, opt)
    raw = acc.unwrap_model(model)
    rng = np.random.default_rng(seed)
    stores = [DatasetStore(d, image_size=IMAGE_SIZE, cache_items=10**6) for d in datasets]
    samplers = [ClipSampler(s, cfg, rng) for s in stores]
    labels = np.concatenate([read_episode(e.path).progress for sm in samplers for e in sm.entries])
    weights = bin_weights(torch.from_numpy(labels[np.isfinite(labels)]).float(), raw.centres)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=[g["lr"] for g in groups], total_steps=steps,
                                                pct_start=max(0.05, 2.0 / steps))
    prompts: dict = {}
    t0 = time.time()
    losses = []
    for step in range(1, steps + 1):
        # clips_per_step > 1: gradients of several clips (both tasks) averaged before one AdamW step
        batches = [samplers[(step + k) % len(samplers)].sample() for k in range(clips_per_step)]
        for b in batches:
            prompts.setdefault(b.task, encode_prompt(raw, b.task))
        loss, _ = optimisation_step(model, opt, acc, batches, [prompts[b.task] for b in batches], weights, cfg)
        sched.step()
        losses.append(loss)
        if step % 50 == 0:
            print(f"step {step}/{steps} loss {np.mean(losses[-50:]):.4f} ({time.time() - t0:.0f} s)", flush=True)
    metrics = {}
    for d, s in zip(datasets, stores):
        m = evaluate(raw, s, EvalSpec(views=1, split="val", clip_types=("normal", "reversed"), pair_with=None))
        metrics[d.name] = {t: {k: round(v, 4) for k, v in m["clip_types"][t].items()} for t in m["clip_types"]}
    return raw, {"steps": steps, "lr": lr, "seed": seed, "frames_per_step": frames_per_step,
                 "clips_per_step": clips_per_step, "freeze_vision": freeze_vision,
                 "backbone_lr_scale": backbone_lr_scale, "train_s": round(time.time() - t0, 1), "val": metrics,
                 "final_loss": float(np.mean(losses[-100:]))}


def save_base(model, folder: Path, info: dict) -> None:
    import torch
    from safetensors.torch import save_file

    tmp = folder.with_name(f".{folder.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.backbone.to(torch.bfloat16).save_pretrained(str(tmp), safe_serialization=True)
    save_file({k: v.detach().to(torch.float32).contiguous() for k, v in model.head.state_dict().items()},
              str(tmp / "progress_head.safetensors"))
    ids = model.token_ids
    (tmp / "anyview_base.json").write_text(json.dumps({
        "format": "anyview-base-1", "prompt": "bytes", "image_size": IMAGE_SIZE,
        "token_ids": {"vision_start": ids.vision_start, "vision_end": ids.vision_end, "image_pad": ids.image_pad,
                      "progress": ids.progress, "pad": ids.pad},
        "recipe": "scripts/pretrain_base.py", **info}, indent=1))
    for f in tmp.iterdir():
        f.chmod(0o644)  # save_pretrained writes 0600; these files ship in the repository
    from rigtools.io import replace_folder
    replace_folder(tmp, folder)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", required=True, help="folder for the simulated pretraining data")
    ap.add_argument("--episodes", type=int, default=160, help="executions per task")
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--frames-per-step", type=int, default=12)
    ap.add_argument("--clips-per-step", type=int, default=1, help="clips whose gradients are averaged per step")
    ap.add_argument("--freeze-vision", action="store_true", help="train the language model and head only")
    ap.add_argument("--backbone-lr-scale", type=float, default=1.0, help="backbone LR = --lr x this (head: --lr)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "adapter" / "data" / "tiny-base"))
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    datasets = make_data(work, args.episodes, args.frames, args.workers)
    model, info = pretrain(datasets, steps=args.steps, lr=args.lr, seed=args.seed, frames_per_step=args.frames_per_step,
                           clips_per_step=args.clips_per_step, freeze_vision=args.freeze_vision,
                           backbone_lr_scale=args.backbone_lr_scale)
    info["data"] = {"tasks": list(TASKS), "episodes_per_task": args.episodes, "frames": args.frames,
                    "cameras": "data cameras --kind train --n 12 --seed 100, 2 views per execution",
                    "image_size": IMAGE_SIZE}
    save_base(model, Path(args.out), info)
    print(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
