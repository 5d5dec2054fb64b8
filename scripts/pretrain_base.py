"""Pretrain the shipped base reward model ``tiny-base`` (adapter/data/tiny-base/).

It plays the role Robometer-4B plays in the paper: a general progress model that LoRA then
adapts to one task and rig. Same code path as the 4B (a Qwen3-VL from ``adapter.backbone``,
Robometer's progress head), at the tiny size, trained fully (backbone and head) on CPU on
simulated executions (successes, recoveries and failures) of all four tasks (PickCube-v1,
PushCube-v1, StackCube-v1, PegInsertionSide-v1), each seen by the wrist camera and one camera
drawn per execution from a training battery (seed 100; the demo's rig is its own calibrated
cameras, the test battery other placements). Odd steps are single frames (a one-frame input has
no position in a clip to exploit, so only the image helps), even steps clips reversed, frozen,
stepped back or shuffled at random (labels follow the frames), so that the clock (the mean label
at each frame index) is no shortcut; lr 3e-4, MSE of the expected progress (bench/RESULTS.md,
"Why the first tiny-base learned nothing", has the measurements behind these choices).

Run (documented in README)::

    python scripts/pretrain_base.py --work /tmp/base-work --episodes 150 --steps 3000

Resumable: the data generation skips executions already written, and training saves its state
(model, optimizer, RNGs) to ``WORK/state/`` every ``--save-every`` steps; rerunning the same
command continues from there (a changed recipe is refused). ``WORK/val.csv`` is the validation
curve: MAE per task and clip type against the clock baseline on the same clips.
It writes ``adapter/data/tiny-base/`` (config.json, model.safetensors in bf16,
progress_head.safetensors, anyview_base.json with the token ids, the recipe and its validation
metrics).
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

TASKS = ("PickCube-v1", "PushCube-v1", "StackCube-v1", "PegInsertionSide-v1")
IMAGE_SIZE = 128


# Camera sets of the pretraining data: ``plain`` (the first bases': 12 square pinhole cameras around the
# workspace and one wrist mount, every execution seen by the wrist camera and one of the 12), ``varied``
# (lenses like users' rigs: 4:3 and 16:9 sensors stretched into the square input as ``--resize square``
# feeds them, radial distortion, wider fields of view, and 6 wrist cameras at random mounts; every
# execution seen by 2 cameras drawn from all 18), ``many`` (the varied lenses on 96 cameras and 24 wrist
# mounts: about one camera of its own per execution). A base pretrained on ``plain`` alone reads the demo's
# 640x480 lenses no better than a constant (bench/RESULTS.md, session 10), and one pretrained on 12 + 12
# cameras reads PickCube's test battery no better than a constant (session 11).
CAMERA_SETS = ("plain", "varied", "many")
# name -> (battery seed, training cameras, random wrist mounts (0: the one fixed wrist camera), varied lenses)
CAMERA_SET_BATTERIES = {"plain": (100, 12, 0, False), "varied": (101, 12, 6, True), "many": (103, 96, 24, True)}


def make_data(work: Path, episodes: int, frames: int, workers: int, tasks=TASKS, cameras: str = "plain",
              failures: bool = False) -> list[Path]:
    """One simulated dataset per task: train / val 90 / 10 %, cameras as ``cameras`` (``CAMERA_SETS``);
    ``varied`` datasets are ``WORK/{task}-varied`` (other executions: seed 101), ``many`` ones
    ``WORK/{task}-many`` (seed 103). With ``failures`` (the varied cameras):
    ``WORK/{task}-failures``, failures only (truncated, perturbed, dropped; seed 102), labelled by their
    stage progress (``episodes.labels``, ``failures="stages"``: at most 0.95, no running maximum): the
    other datasets' failures are masked (the paper's rule for adaptation), so without these a base never
    sees what a failed execution's last frames are worth."""
    from episodes.batteries import battery, battery_to_yaml
    from episodes.sim import SimSettings, generate
    from rigtools.rig import rig_from_dict

    import yaml

    if cameras not in CAMERA_SETS:
        raise ValueError(f"cameras must be one of {', '.join(CAMERA_SETS)}, got {cameras!r}")
    if failures and cameras != "varied":
        raise ValueError("the failure datasets are seen by the varied cameras")
    battery_seed, n_cameras, mounts, varied = CAMERA_SET_BATTERIES[cameras]
    seed = 102 if failures else battery_seed       # the executions' seed
    out = []
    for task in tasks:
        name = f"{task}-failures" if failures else task if cameras == "plain" else f"{task}-{cameras}"
        cams, groups = battery("train", task=task, n=n_cameras, seed=battery_seed, wrist=True,
                               config=_small_battery(varied, wrist_mounts=mounts))
        text = battery_to_yaml(cams, groups)
        rig_path = work / f"{name}-rig.yaml"
        if not rig_path.exists():
            rig_path.write_text(text)
        rig = rig_from_dict(yaml.safe_load(rig_path.read_text()), source=rig_path)
        settings = SimSettings(task=task, episodes=episodes, frames=frames, seed=seed,
                               views_per_episode=2 if varied else 1,
                               always_groups=() if varied else ("wrist",), split=(0.9, 0.1, 0.0),
                               **({"mix": (0.0, 0.0, 1.0), "failure_labels": "stages"} if failures else {}))
        out.append(work / name)
        if _complete(work / name, episodes=episodes, frames=frames, rig_text=rig_path.read_text()):
            continue      # nothing to render, and the folder may be a read-only link to an earlier run's data
        generate(settings, rig=rig, rig_text=rig_path.read_text(), out=work / name, workers=workers,
                 groups={c: g for g, names in groups.items() for c in names})
    return out


def _complete(folder: Path, *, episodes: int, frames: int, rig_text: str) -> bool:
    """Whether ``folder`` holds a finished dataset of these settings (every execution listed and written)."""
    import hashlib

    f = folder / "dataset.json"
    if not f.is_file():
        return False
    m = json.loads(f.read_text())
    st = m.get("settings", {})
    return (st.get("episodes") == episodes and st.get("frames") == frames and len(m.get("episodes", [])) == episodes
            and st.get("rig_sha256") == hashlib.sha256(rig_text.encode()).hexdigest()
            and all((folder / e["name"] / "episode.json").is_file() for e in m["episodes"]))


# Vision towers the base may carry in its own config.json (the tests' random ``tiny`` model keeps
# adapter.backbone.tiny_config's tower); every one keeps patch x merge = 32 px (the token stride of
# the rays), so the language model sees the same 16 tokens per 128 px frame: ``wide`` widens and
# deepens the tower, ``fine`` gives it 8 px patches (256 per frame, merged 4 x 4 into the 16 tokens).
# bench/bench_base_probe.py compares them.
VISION_PRESETS = {
    "tiny": {},
    "wide": {"depth": 6, "hidden_size": 256, "intermediate_size": 1024, "num_heads": 4,
             "deepstack_visual_indexes": [2]},
    "fine": {"patch_size": 8, "spatial_merge_size": 4},
}


def init_random_base(folder: Path, *, vision: dict, seed: int, text: dict | None = None) -> Path:
    """A randomly initialised base folder: the tiny Qwen3-VL with ``vision`` overriding its tower's config
    (and ``text``, when given, its language model's: e.g. more attention heads).

    The folder (config.json, model.safetensors, anyview_base.json; no progress head) is what
    ``AdapterConfig(backbone=folder)`` builds from, so pretraining goes through the same loading path
    as the shipped base. Written once; an existing folder with the same config is reused.
    """
    import torch
    from transformers import Qwen3VLModel

    from adapter.backbone import TINY_IDS, tiny_config

    text = text or None
    config = tiny_config()
    for k, v in vision.items():
        setattr(config.vision_config, k, v)
    for k, v in (text or {}).items():
        setattr(config.text_config, k, v)
    done = folder / "anyview_base.json"
    if done.is_file():
        info = json.loads(done.read_text())
        if info.get("vision") == vision and info.get("text") == text:
            return folder
    torch.manual_seed(seed)
    model = Qwen3VLModel(config)
    tmp = folder.with_name(f".{folder.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save_pretrained(str(tmp), safe_serialization=True)
    info = _base_info(TINY_IDS) | {"vision": vision} | ({"text": text} if text else {})
    (tmp / "anyview_base.json").write_text(json.dumps(info, indent=1))
    from rigtools.io import replace_folder
    replace_folder(tmp, folder)
    return folder


def _base_info(ids, prompt: str = "bytes") -> dict:
    """The part of anyview_base.json that says how the folder is read (token ids, prompt encoding)."""
    return {"format": "anyview-base-1", "prompt": prompt, "image_size": IMAGE_SIZE,
            "token_ids": {"vision_start": ids.vision_start, "vision_end": ids.vision_end, "image_pad": ids.image_pad,
                          "progress": ids.progress, "pad": ids.pad}}


def _small_battery(varied: bool = False, *, wrist_mounts: int = 6):
    from episodes.batteries import BatteryConfig
    if not varied:
        return BatteryConfig(size_px=IMAGE_SIZE)
    return BatteryConfig(size_px=IMAGE_SIZE, fov_deg=(40.0, 70.0), aspects=(1.0, 4 / 3, 16 / 9), k1=(-0.15, 0.05),
                         wrist_mounts=wrist_mounts)


def lr_factor(step: int, steps: int) -> float:
    """Linear warm-up over 5 % of the steps (at least one), then cosine decay to 4 % of the peak."""
    import math

    warm = max(1, round(0.05 * steps))
    if step < warm:
        return (step + 1) / warm
    t = (step - warm) / max(1, steps - warm)
    return 0.04 + 0.96 * 0.5 * (1 + math.cos(math.pi * t))


class FrameSampler:
    """Single frames (any labeled training execution, view and time step) of several datasets.

    A one-frame "clip" has no frame position to exploit, so these batches can only be fit by
    reading the image; they are what teaches the random vision tower and decoder to see.
    """

    def __init__(self, stores, rng: np.random.Generator):
        self.items = []                                    # (store, episode name)
        for s in stores:
            self.items += [(s, e.name) for e in s.split("train") if e.labeled]
        self.rng = rng

    def sample(self, n: int, prompt_of) -> tuple:
        import torch

        frames, target, prompts = [], [], []
        for _ in range(n):
            store, name = self.items[int(self.rng.integers(len(self.items)))]
            d = store.load(name)
            t, v = int(self.rng.integers(d.frames.shape[0])), int(self.rng.integers(d.frames.shape[1]))
            frames.append(d.frames[t, v])
            target.append(d.progress[t])
            prompts.append(prompt_of(d.task))
        x = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float().div(255)[:, None, None]  # (n, 1, 1, 3, S, S)
        return x, torch.tensor(target, dtype=torch.float32)[:, None], prompts             # target (n, 1)


VAL_CLIP_TYPES = ("normal", "reversed", "frozen")


def validate(model, stores, *, max_episodes: int, val_lengths: tuple[int, ...] = ()) -> dict:
    """MAE / tau_a per task and clip type on the val split, with the clock baseline's MAE on the same clips
    (the clock sees only each clip's frame positions: on a reversed clip it predicts the forward curve)."""
    from experiments.baselines import fit_baselines
    from experiments.evaluate import EvalSpec, evaluate
    from rigtools.episode import read_episode

    model.eval()
    out = {}
    for s in stores:
        m = evaluate(model, s, EvalSpec(views=1, split="val", clip_types=VAL_CLIP_TYPES, pair_with=None,
                                        max_episodes=max_episodes))
        clock = fit_baselines([read_episode(e.path).progress for e in s.split("train") if e.labeled])
        task = s.root.name
        out[task] = {}
        for t in VAL_CLIP_TYPES:
            clips = [c for c in m["per_clip"] if c["clip_type"] == t and c["label"] is not None]
            clock_err = [np.abs(clock.predict("clock", len(c["label"])) - np.asarray(c["label"])).mean()
                         for c in clips]
            out[task][t] = {**{k: round(v, 4) for k, v in m["clip_types"][t].items()},
                            "clock_mae": round(float(np.mean(clock_err)), 4)}
        for L in val_lengths:
            out[task][f"normal_{L}"] = short_normal_val(model, s, length=L, max_episodes=max_episodes)
    model.train()
    return out


def short_normal_val(model, store, *, length: int, max_episodes: int) -> dict:
    """MAE on normal clips of ``length`` frames spread evenly over each val execution (``even_frames``),
    every view, beside the clock fitted on the training executions subsampled the same way (the clock
    of a dataset rendered with ``--frames length``)."""
    import torch

    from adapter.predict import encode_prompt
    from experiments.baselines import fit_baselines
    from rigtools.episode import read_episode

    train = [np.asarray(read_episode(e.path).progress, float) for e in store.split("train") if e.labeled]
    clock = fit_baselines([y[even_frames(len(y), length)] for y in train]).predict("clock", length)
    val = [e for e in store.split("val") if e.labeled][: max_episodes or None]
    errs, clock_errs = [], []
    with torch.no_grad():
        for e in val:
            d = store.load(e.name)                                                     # frames (F, V, S, S, 3)
            keep = even_frames(d.frames.shape[0], length)
            y = np.asarray(d.progress, float)[keep]
            x = torch.from_numpy(d.frames[keep]).permute(1, 0, 4, 2, 3).float().div(255)[:, :, None]  # (V, L, 1, 3, S, S)
            p = model(x, [encode_prompt(model, d.task)] * x.shape[0])["progress"].numpy()            # (V, L)
            errs += list(np.abs(p - y).mean(axis=1))
            clock_errs += [float(np.abs(clock - y).mean())] * x.shape[0]
    return {"mae": round(float(np.mean(errs)), 4), "clips": len(errs), "clock_mae": round(float(np.mean(clock_errs)), 4)}


def _append_val_row(path: Path, step: int, val: dict) -> None:
    import csv

    rows = [{"step": step, "task": task, "clip_type": t, **v} for task, per in val.items() for t, v in per.items()]
    new = not path.is_file()
    with open(path, "a", newline="") as f:
        # the curve's columns; eval's other metrics (VOC, alignment, ...) stay in train.log's JSON lines
        w = csv.DictWriter(f, fieldnames=["step", "task", "clip_type", "mae", "tau_a", "clips", "clock_mae"],
                           extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerows(rows)


def pretrain(datasets: list[Path], *, steps: int, lr: float, seed: int, frames_per_step: int = 8,
             clips_per_step: int = 4, frame_batch: int = 32, objective: str = "mse", freeze_vision: bool = False,
             backbone_lr_scale: float = 1.0, p_shuffle: float = 0.25, vision: str = "tiny", normal_clips: int = 0,
             normal_lengths: tuple[int, ...] = (), val_lengths: tuple[int, ...] = (8,), prompt: str = "bytes",
             state_dir: Path | None = None, save_every: int = 100, val_every: int = 500,
             val_episodes: int = 8, init: Path | None = None) -> tuple[object, dict]:
    """Full pretraining of the tiny model (backbone and head), from random weights or, with ``init``, from
    an earlier base's (its backbone and head; the optimizer and the LR schedule start afresh).

    Steps alternate two batch kinds: ``frame_batch`` single frames (image reading), and
    ``clips_per_step`` augmented clips of ``frames_per_step`` frames (the sequence form LoRA and
    evaluation use; reversed / frozen / stepped-back / shuffled (``p_shuffle``) so frame position
    alone is no help); with ``normal_clips`` even steps add a second loss term on that many normal
    clips (whole executions in time order, what validation and ``eval`` score as normal): normal
    clips weighted up, since there the clock is strongest and position and image together can beat it;
    ``normal_lengths`` draws each step's normal-clip length from these (frames spread evenly over the
    execution, as ``data sim --frames`` keeps them: the demo's executions have 8 frames, the
    pretraining data 24), empty for whole executions.
    ``vision``: a ``VISION_PRESETS`` tower (the base then carries it in its config.json). ``objective``: ``mse`` regresses the expected progress (it learns image
    features from random weights on CPU where the paper's CE + MSE with bin weights did not, see
    bench/RESULTS.md); ``paper`` is that CE + MSE objective; ``ce`` the same without the bin weights. With ``state_dir`` the run saves its
    state there every ``save_every`` steps and resumes from it (the recipe must match), and
    validates every ``val_every`` steps on the first ``val_episodes`` val executions of each task
    (whole clips, and normal clips of each of ``val_lengths`` frames: ``short_normal_val``)
    (``state_dir/../val.csv``).
    """
    import torch

    from adapter.loss import bin_weights, objective_terms, progress_loss
    from adapter.model import AdapterConfig, AnyviewMeter
    from adapter.predict import encode_prompt
    from episodes.clips import AugmentConfig
    from episodes.loader import DatasetStore
    from rigtools.episode import read_episode
    from experiments.presets import load_config
    from experiments.train import ClipSampler, load_resume_state, save_resume_state

    recipe = {"steps": steps, "lr": lr, "seed": seed, "objective": objective, "frame_batch": frame_batch,
              "frames_per_step": frames_per_step, "clips_per_step": clips_per_step, "freeze_vision": freeze_vision,
              "backbone_lr_scale": backbone_lr_scale, "p_shuffle": p_shuffle,
              "datasets": [d.name for d in datasets]}
    if vision != "tiny" or normal_clips:   # recipes of earlier runs (without these keys) still resume
        recipe |= {"vision": vision, "normal_clips": normal_clips}
    if normal_lengths:
        recipe |= {"normal_lengths": list(normal_lengths)}
    if prompt != "bytes":
        recipe |= {"prompt": prompt}
    if init is not None:
        base = json.loads((Path(init) / "anyview_base.json").read_text())
        if base.get("prompt", "bytes") != prompt or vision != "tiny":
            raise SystemExit(f"{init}: a base with prompt {base.get('prompt', 'bytes')!r} and the tiny tower; "
                             f"this run has --prompt {prompt} --vision {vision}")
        recipe |= {"init": str(init)}
    torch.set_num_threads(2)
    torch.manual_seed(seed)
    cfg = load_config("r1", steps=steps, image_size=IMAGE_SIZE, frames_per_step=frames_per_step, augment="real",
                      seed=seed)
    backbone = "tiny" if init is None else str(init)
    if vision != "tiny":
        if state_dir is None:
            raise ValueError("a vision preset other than tiny needs a state_dir (its random base is written beside it)")
        backbone = str(init_random_base(state_dir.parent / f"init-{vision}", vision=VISION_PRESETS[vision], seed=seed))
    model = AnyviewMeter(AdapterConfig(backbone=backbone, use_lora=False, image_size=IMAGE_SIZE, seed=seed))
    from adapter.backbone import BASE_PROMPT_FORMS
    model.sequence_form = BASE_PROMPT_FORMS[prompt]   # training, validation and the saved base read the same prompt
    for p in model.backbone.parameters():   # full pretraining: backbone and head
        p.requires_grad = True
    if freeze_vision:  # keep the random vision tower's features (a probe reads progress from them)
        for p in model.backbone.visual.parameters():
            p.requires_grad = False
    backbone = [p for p in model.backbone.parameters() if p.requires_grad]
    rest = [p for n, p in model.named_parameters() if p.requires_grad and not n.startswith("backbone.")]
    groups = [{"params": rest, "lr": lr}] + ([{"params": backbone, "lr": lr * backbone_lr_scale}] if backbone else [])
    opt = torch.optim.AdamW(groups, lr=lr, weight_decay=0.01)
    rng = np.random.default_rng(seed)
    stores = [DatasetStore(d, image_size=IMAGE_SIZE, cache_items=10**6) for d in datasets]
    augment = AugmentConfig(p_shuffle=p_shuffle)
    samplers = [ClipSampler(s, cfg, rng, augment_config=augment) for s in stores]
    frames = FrameSampler(stores, rng)
    labels = np.concatenate([read_episode(e.path).progress for sm in samplers for e in sm.entries])
    weights = bin_weights(torch.from_numpy(labels[np.isfinite(labels)]).float(), model.centres)
    prompts: dict = {}

    def prompt_of(task):
        return prompts.setdefault(task, encode_prompt(model, task))

    done, losses = 0, []
    if state_dir is not None:
        state_dir.mkdir(parents=True, exist_ok=True)
        recipe_file = state_dir / "recipe.json"
        saved = json.loads(recipe_file.read_text()) if recipe_file.is_file() else None
        same = lambda a, b: {k: v for k, v in a.items() if k not in ("steps", "schedule")} == \
            {k: v for k, v in b.items() if k not in ("steps", "schedule")}
        if saved is not None and not same(saved, recipe):
            raise SystemExit(f"{recipe_file}: a run with another recipe is there; use another --work")
        done, best = load_resume_state(state_dir, model, opt, rng)
        losses = list(best.get("losses", []))
        # --steps may change on resume (a shorter or longer cosine from there on): recorded in the recipe
        recipe["schedule"] = list((saved or {}).get("schedule", []))
        if saved is not None and saved["steps"] != steps:
            if steps < done:
                raise SystemExit(f"{recipe_file}: --steps {steps} is below the {done} steps already done")
            recipe["schedule"].append({"at_step": done, "steps_from": saved["steps"], "steps_to": steps})
        recipe_file.write_text(json.dumps(recipe, indent=1))
        if done:
            print(f"resumed at step {done}" + (f" (schedule: {recipe['schedule']})" if recipe["schedule"] else ""),
                  flush=True)
    # the schedule is a pure function of the step, so a resumed run continues it exactly
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s + done, steps))

    terms = objective_terms(objective, weights)
    params = [p for p in model.parameters() if p.requires_grad]
    val_csv = state_dir.parent / "val.csv" if state_dir is not None else None
    model.train()
    t0 = time.time()
    for step in range(done + 1, steps + 1):
        if step % 2 or clips_per_step == 0:
            x, y, ps = frames.sample(frame_batch, prompt_of)
        else:
            clips = [samplers[(step + k) % len(samplers)].sample() for k in range(clips_per_step)]
            x = torch.cat([c.frames for c in clips])                        # (B, T, 1, 3, S, S)
            y = torch.cat([c.target for c in clips])                        # (B, T)
            ps = [prompt_of(c.task) for c in clips]
        out = model(x, ps)
        loss = progress_loss(out["readout_probs"], out["progress"], y, torch.ones_like(y, dtype=torch.bool),
                             model.centres, **terms)
        if normal_clips and not (step % 2 or clips_per_step == 0):   # normal clips weighted up: their own term
            xn, yn, pn = normal_clips_batch(stores, rng, n=normal_clips, prompt_of=prompt_of, lengths=normal_lengths)
            on = model(xn, pn)
            loss = loss + progress_loss(on["readout_probs"], on["progress"], yn, torch.ones_like(yn, dtype=torch.bool),
                                        model.centres, **terms)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if step % 50 == 0:
            print(f"step {step}/{steps} loss {np.mean(losses[-50:]):.4f} ({time.time() - t0:.0f} s)", flush=True)
        if val_csv is not None and (step % val_every == 0 or step == steps):
            val = validate(model, stores, max_episodes=val_episodes, val_lengths=val_lengths)
            _append_val_row(val_csv, step, val)
            print(json.dumps({"step": step, "val": val}), flush=True)
        if state_dir is not None and (step % save_every == 0 or step == steps):
            save_resume_state(state_dir, model, opt, step=step, best={"losses": losses}, rng=rng)
    train_s = time.time() - t0
    metrics = validate(model, stores, max_episodes=0, val_lengths=val_lengths)
    model.eval()
    return model, {**{k: v for k, v in recipe.items() if k != "datasets"},
                   "train_s_this_process": round(train_s, 1), "val": metrics,
                   "final_loss": float(np.mean(losses[-100:]))}


def even_frames(F: int, length: int) -> np.ndarray:
    """Indices of ``length`` frames spread evenly over an execution of ``F`` (first and last kept): the
    frames ``data sim --frames length`` would have kept of the same execution (it subsamples evenly)."""
    if not 2 <= length <= F:
        raise ValueError(f"a normal clip of {length} frames from an execution of {F}")
    return np.round(np.linspace(0, F - 1, length)).astype(int)


def normal_clips_batch(stores, rng: np.random.Generator, *, n: int, prompt_of,
                       lengths: tuple[int, ...] = ()) -> tuple:
    """``n`` normal clips: whole labelled training executions in time order, one random view each (the
    clips validation and ``eval`` score as ``normal``), all of one length drawn from ``lengths`` (frames
    spread evenly over the execution, ``even_frames``; empty: every frame). Returns frames
    (n, L, 1, 3, S, S), target (n, L), prompts; executions of one dataset share F (every pretraining
    dataset has the same ``--frames``)."""
    import torch

    L = int(lengths[int(rng.integers(len(lengths)))]) if lengths else None
    xs, ys, ps = [], [], []
    for _ in range(n):
        store = stores[int(rng.integers(len(stores)))]
        names = [e.name for e in store.split("train") if e.labeled]
        d = store.load(names[int(rng.integers(len(names)))])                           # frames (F, V, S, S, 3)
        v = int(rng.integers(d.frames.shape[1]))
        keep = even_frames(d.frames.shape[0], L) if L else np.arange(d.frames.shape[0])
        xs.append(torch.from_numpy(d.frames[keep, v]).permute(0, 3, 1, 2).float().div(255)[:, None])  # (L, 1, 3, S, S)
        ys.append(torch.from_numpy(np.asarray(d.progress, np.float32)[keep]))
        ps.append(prompt_of(d.task))
    return torch.stack(xs), torch.stack(ys), ps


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
        **_base_info(ids, info.get("prompt", "bytes")), "recipe": "scripts/pretrain_base.py", **info}, indent=1))
    for f in tmp.iterdir():
        f.chmod(0o644)  # save_pretrained writes 0600; these files ship in the repository
    from rigtools.io import replace_folder
    replace_folder(tmp, folder)


def main() -> None:
    from adapter.backbone import BASE_PROMPT_FORMS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", required=True, help="folder for the simulated pretraining data")
    ap.add_argument("--episodes", type=int, default=150, help="executions per task")
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--cameras", choices=CAMERA_SETS + ("both",), default="plain",
                    help="the data's camera set (CAMERA_SETS); both: the plain and the varied datasets together")
    ap.add_argument("--varied-episodes", type=int, default=100, help="executions per task of the varied datasets")
    ap.add_argument("--many-episodes", type=int, default=0,
                    help="add WORK/{task}-many: this many executions per task, each seen by 2 of 96 cameras and 24 "
                         "wrist mounts with the varied lenses (0: none)")
    ap.add_argument("--failure-episodes", type=int, default=0,
                    help="add WORK/{task}-failures: this many failures per task labelled by stage progress, seen by "
                         "the varied cameras (0: none)")
    ap.add_argument("--init", help="start from this base folder's weights (backbone and head) instead of random ones")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--lr", type=float, default=3e-4, help="peak LR (1e-3 cannot even fit 24 frames)")
    ap.add_argument("--frame-batch", type=int, default=32, help="single frames per odd step")
    ap.add_argument("--frames-per-step", type=int, default=8, help="frames of each augmented clip (even steps)")
    ap.add_argument("--clips-per-step", type=int, default=4, help="augmented clips per even step (0: frames only)")
    ap.add_argument("--objective", choices=("mse", "paper", "ce"), default="mse",
                    help="ce: the paper's CE + 0.5 MSE without its bin weights (adapter.loss.objective_terms)")
    ap.add_argument("--freeze-vision", action="store_true", help="train the language model and head only")
    ap.add_argument("--backbone-lr-scale", type=float, default=1.0, help="backbone LR = --lr x this (head: --lr)")
    ap.add_argument("--p-shuffle", type=float, default=0.25, help="probability that a clip's frame order is shuffled")
    ap.add_argument("--vision", choices=tuple(VISION_PRESETS), default="tiny",
                    help="the vision tower (VISION_PRESETS; the base carries it in its config.json)")
    ap.add_argument("--normal-clips", type=int, default=0,
                    help="unaugmented, time-ordered clips added to each even step (weights normal clips up)")
    ap.add_argument("--normal-lengths", default="",
                    help="comma-separated lengths of the normal clips (frames spread evenly over the execution; "
                         "default: every frame)")
    ap.add_argument("--prompt", choices=tuple(BASE_PROMPT_FORMS), default="bytes",
                    help="bytes: the short byte prompt; bytes-labelled: it with 'Frame k: ' before each time step "
                         "after the first (the clip position as text; the base is then read with --sequence labelled)")
    ap.add_argument("--save-every", type=int, default=100, help="steps between saved states (resume)")
    ap.add_argument("--val-every", type=int, default=500, help="steps between validations (WORK/val.csv)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "adapter" / "data" / "tiny-base"))
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    datasets, sets = [], []
    if args.cameras in ("plain", "both"):
        datasets += make_data(work, args.episodes, args.frames, args.workers)
        sets.append({"cameras": "data cameras --kind train --n 12 --seed 100 --wrist: the wrist camera + 1 drawn per "
                                "execution", "episodes_per_task": args.episodes})
    if args.cameras in ("varied", "both"):
        n = args.episodes if args.cameras == "varied" else args.varied_episodes
        datasets += make_data(work, n, args.frames, args.workers, cameras="varied")
        sets.append({"cameras": "seed 101: 12 cameras (FOV 40-70 deg, sensors 1:1 / 4:3 / 16:9 stretched to the "
                                "square, k1 in [-0.15, 0.05]) and 6 wrist cameras at random mounts, 2 drawn per "
                                "execution", "episodes_per_task": n})
    if args.many_episodes:
        datasets += make_data(work, args.many_episodes, args.frames, args.workers, cameras="many")
        sets.append({"cameras": "seed 103: 96 cameras (the varied lenses) and 24 wrist cameras at random mounts, 2 "
                                "drawn per execution", "episodes_per_task": args.many_episodes})
    if args.failure_episodes:
        datasets += make_data(work, args.failure_episodes, args.frames, args.workers, cameras="varied", failures=True)
        sets.append({"cameras": "the varied cameras (seed 101), 2 drawn per execution; failures only (seed 102), "
                                "labelled by stage progress", "episodes_per_task": args.failure_episodes})
    model, info = pretrain(datasets, steps=args.steps, lr=args.lr, seed=args.seed, frames_per_step=args.frames_per_step,
                           clips_per_step=args.clips_per_step, frame_batch=args.frame_batch,
                           objective=args.objective, freeze_vision=args.freeze_vision,
                           backbone_lr_scale=args.backbone_lr_scale, p_shuffle=args.p_shuffle,
                           vision=args.vision, normal_clips=args.normal_clips,
                           normal_lengths=tuple(int(x) for x in args.normal_lengths.split(",") if x),
                           prompt=args.prompt,
                           state_dir=work / "state", save_every=args.save_every, val_every=args.val_every,
                           init=Path(args.init) if args.init else None)
    info["data"] = {"tasks": list(TASKS), "frames": args.frames, "image_size": IMAGE_SIZE, "sets": sets}
    save_base(model, Path(args.out), info)
    print(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
