"""The trainer (``anyview train``) on Hugging Face Accelerate.

One clip per step: an episode of the training split, one camera (or two synchronized ones), and
``frames_per_step`` frames drawn from its 32-frame clip (labels follow the displayed frames).
AdamW with the paper's two learning-rate groups, gradient clipping, bf16 on GPU / fp32 on CPU,
optional gradient checkpointing, periodic validation with the best checkpoint kept by
validation MAE, CSV and TensorBoard logs, a progress bar.

Run folder::

    RUN_DIR/config.json        the TrainConfig, the adapter config, data paths
    RUN_DIR/best/              best checkpoint by validation MAE (adapter checkpoint folder)
    RUN_DIR/last/              resume state: model/ (adapter), optimizer.safetensors, rng.safetensors, state.json
    RUN_DIR/log.csv            step, loss, grad_norm, val_mae, val_tau_a, elapsed_s, and at validation
                               steps patch_out_norm, qk_alpha_abs (how far the zero-initialised
                               geometry has moved; ``AnyviewMeter.geometry_norms``)
    RUN_DIR/tb/                TensorBoard events

``last/`` is replaced atomically every ``save_every`` steps (built in a temporary folder, then
swapped by renames), so a run killed at any moment resumes with ``--resume`` losing at most one
interval. No pickles: tensors in safetensors, the rest in JSON.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from rigtools.errors import InputError

from .presets import TrainConfig

LOG_CORE = ("step", "loss", "grad_norm", "val_mae", "val_tau_a", "elapsed_s")
LOG_FIELDS = LOG_CORE + ("patch_out_norm", "qk_alpha_abs")   # logs of older runs lack the last two


def resolve_image_size(cfg: TrainConfig, backbone: str) -> TrainConfig:
    """``cfg`` with ``image_size`` 0 replaced by the backbone's (``adapter.model.default_image_size``); a size
    given is kept."""
    from adapter.model import default_image_size

    return cfg if cfg.image_size else replace(cfg, image_size=default_image_size(backbone))


def adapter_config(cfg: TrainConfig, backbone: str):
    from adapter.model import AdapterConfig

    try:
        return AdapterConfig(backbone=backbone, geometry=cfg.geometry, attention=cfg.attention, readout=cfg.readout,
                             image_size=cfg.image_size, seed=cfg.seed, ray_offset_scale=cfg.ray_offset_scale)
    except ValueError as exc:
        raise InputError(f"training setting {exc}") from None


@dataclass
class Batch:
    """One training step's clip. frames (1, T, V, 3, S, S); rays (1, T, V, N, 6); target/labeled (1, T)."""

    frames: torch.Tensor
    rays: torch.Tensor
    target: torch.Tensor
    labeled: torch.Tensor
    task: str
    name: str
    views: tuple[str, ...]


class ClipSampler:
    """Draws training clips (episode, cameras, frames) from a dataset's train split."""

    def __init__(self, store, cfg: TrainConfig, rng: np.random.Generator, *, augment_config=None):
        from episodes.clips import AugmentConfig

        self.store, self.cfg, self.rng = store, cfg, rng
        self.augment_config = augment_config or AugmentConfig()   # used when cfg.augment == "real"
        entries = store.split("train")
        if cfg.consistency_weight <= 0:
            entries = [e for e in entries if e.labeled]  # unlabeled clips contribute nothing to the loss
        if not entries:
            raise InputError("has no labeled training episodes (split train)", source=store.root)
        self.entries = entries

    def views_for(self, data) -> list[str]:
        views = list(data.views)
        if self.cfg.views == 1:
            return [views[int(self.rng.integers(len(views)))]]
        pair = [v for v in views if self.cfg.pair_with and data.groups[v] == self.cfg.pair_with]
        others = [v for v in views if v not in pair]
        if pair and others:
            return [others[int(self.rng.integers(len(others)))], pair[0]]
        if len(views) < 2:
            raise InputError(f"episode {data.name} has one view; a two-view preset needs two", source=self.store.root)
        a, b = self.rng.choice(len(views), size=2, replace=False)
        return [views[int(a)], views[int(b)]]

    def sample(self) -> Batch:
        from episodes.clips import augmented_order, draw_frames
        from episodes.loader import make_clip

        entry = self.entries[int(self.rng.integers(len(self.entries)))]
        data = self.store.load(entry.name)
        n = len(data.progress)
        order = np.arange(n)
        if self.cfg.augment == "real":
            order, _ = augmented_order(n, rng=self.rng, config=self.augment_config)
        frames = draw_frames(order, self.cfg.frames_per_step, rng=self.rng)
        clip = make_clip(data, views=self.views_for(data), order=frames)
        target = torch.from_numpy(np.nan_to_num(clip.progress, nan=0.0))[None]
        labeled = torch.full_like(target, bool(clip.labeled), dtype=torch.bool)
        return Batch(torch.from_numpy(clip.frames)[None], torch.from_numpy(clip.rays)[None], target, labeled,
                     data.task, data.name, clip.views)


# ---- resume state ----------------------------------------------------------------------------

def save_resume_state(run_dir: Path, model, optimizer, *, step: int, best: dict, rng: np.random.Generator) -> None:
    from safetensors.torch import save_file

    from adapter.checkpoint import save_checkpoint
    from rigtools.io import replace_folder

    tmp = Path(tempfile.mkdtemp(prefix=".last.", dir=run_dir))
    try:
        save_checkpoint(model, tmp / "model")
        opt = optimizer.state_dict()
        tensors = {}
        for idx, st in opt["state"].items():
            for k, v in st.items():
                tensors[f"{idx}.{k}"] = (v if torch.is_tensor(v) else torch.tensor(v)).detach().cpu().contiguous()
        save_file(tensors, str(tmp / "optimizer.safetensors"))
        rng_t = {"torch_cpu": torch.get_rng_state()}
        if torch.cuda.is_available():
            for i, s in enumerate(torch.cuda.get_rng_state_all()):
                rng_t[f"torch_cuda{i}"] = s
        save_file(rng_t, str(tmp / "rng.safetensors"))
        groups = [{k: v for k, v in g.items() if k != "params"} for g in opt["param_groups"]]
        (tmp / "state.json").write_text(json.dumps({"step": step, "best": best, "param_groups": groups,
                                                    "numpy_rng": rng.bit_generator.state}))
        replace_folder(tmp, run_dir / "last")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def load_resume_state(run_dir: Path, model, optimizer, rng: np.random.Generator) -> tuple[int, dict]:
    """Restore model, optimizer and RNG from ``last/`` (or its ``.last.old`` twin after a crash mid-swap)."""
    folder = run_dir / "last"
    if not (folder / "state.json").is_file():
        alt = run_dir / ".last.old"
        if (alt / "state.json").is_file():
            folder = alt
        else:
            return 0, {}
    try:
        state = json.loads((folder / "state.json").read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"the resume state is damaged ({exc}); resume from an intact copy or use a new --out",
                         source=folder / "state.json") from None
    from adapter.backbone import load_tensors
    from adapter.checkpoint import CONFIG_NAME, check_backbone_fingerprint, read_config
    if (folder / "model" / CONFIG_NAME).is_file():
        # the run's model was rebuilt from its seed: it must be the backbone the run trained on
        check_backbone_fingerprint(read_config(folder / "model"), model.backbone, config=model.config,
                                   source=folder / "model")
    weights = load_tensors(folder / "model" / "adapter.safetensors")
    model.load_state_dict(weights, strict=False)
    tensors = load_tensors(folder / "optimizer.safetensors")
    opt_state: dict = {}
    for key, t in tensors.items():
        idx, k = key.split(".", 1)
        opt_state.setdefault(int(idx), {})[k] = t
    sd = optimizer.state_dict()
    for g, saved in zip(sd["param_groups"], state["param_groups"]):
        g.update({k: v for k, v in saved.items() if k != "params"})
    optimizer.load_state_dict({"state": opt_state, "param_groups": sd["param_groups"]})
    rng_t = load_tensors(folder / "rng.safetensors")
    torch.set_rng_state(rng_t["torch_cpu"])
    if torch.cuda.is_available():
        cuda = [rng_t[k] for k in sorted(rng_t) if k.startswith("torch_cuda")]
        if cuda:
            torch.cuda.set_rng_state_all(cuda)
    rng.bit_generator.state = state["numpy_rng"]
    return int(state["step"]), state.get("best") or {}


def _truncate_log(path: Path, step: int) -> None:
    """Drop log rows after ``step`` (they belong to the interval lost by a kill)."""
    if not path.is_file():
        return
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            # a row cut short by the kill has missing fields: drop it with the rest of the lost interval
            if any(r.get(k) is None for k in LOG_CORE) or not r["step"].isdigit() or int(r["step"]) > step:
                continue
            rows.append(r)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_FIELDS, restval="")
        w.writeheader()
        w.writerows(rows)


# ---- training --------------------------------------------------------------------------------

GEOMETRY_GROUPS = ("geometry", "qk-gain")   # AnyviewMeter.parameter_groups' names of the ray paths


def geometry_lr_factor(step: int, warmup_steps: int) -> float:
    """Scale of the geometry groups' rates at ``step`` (0-based): ``(step + 1) / warmup_steps`` up
    to 1; 1 throughout without warm-up."""
    return 1.0 if warmup_steps <= 0 else min(1.0, (step + 1) / warmup_steps)


def optimisation_step(model, optimizer, accelerator, batch: Batch | list[Batch], prompt_ids: list[int] | list[list[int]],
                      bin_weight: torch.Tensor, cfg: TrainConfig) -> tuple[float, float]:
    """One AdamW step: forward (autocast), loss, backward, clip, step.

    Args:
        batch: one clip (the paper's setting), or several whose gradients are averaged (each
            clip's loss divided by their number) before the step; ``prompt_ids`` then has one
            prompt per clip.

    Returns:
        (mean loss, gradient norm before clipping).
    """
    from adapter.loss import objective_terms, progress_loss

    batches = batch if isinstance(batch, list) else [batch]
    prompts = prompt_ids if isinstance(batch, list) else [prompt_ids]
    raw = accelerator.unwrap_model(model)
    dev = accelerator.device
    objective = objective_terms(cfg.objective, bin_weight.to(dev))
    optimizer.zero_grad(set_to_none=True)
    total = 0.0
    for b, p in zip(batches, prompts):
        with accelerator.autocast():
            out = model(b.frames.to(dev), [p], b.rays.to(dev))
            loss = progress_loss(out["readout_probs"].float(), out["progress"].float(), b.target.to(dev).float(),
                                 b.labeled.to(dev), raw.centres.to(dev), per_view_probs=out["probs"].float(),
                                 consistency_weight=cfg.consistency_weight, **objective)
        accelerator.backward(loss / len(batches))
        total += float(loss.item())
    grad_norm = accelerator.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], cfg.grad_clip)
    optimizer.step()
    return total / len(batches), float(grad_norm)


def train(cfg: TrainConfig, *, data: str | Path, out: str | Path, backbone: str = "tiny", resume: bool = False,
          val_data: str | Path | None = None, progress: bool = True, cache_dir: str | Path | None = None) -> dict:
    """Train (or resume) a run; returns ``{"step", "best"}`` (plus ``note`` when there was no validation).

    Without labeled validation episodes (split val) the run trains without validation and
    ``best/`` is the last step. The frozen vision tower's output is computed once per image
    (``experiments.vision_cache``): training, validation and later evaluations reuse it.

    Raises:
        InputError: unusable data, an existing run without ``--resume``, a run made with other settings.
    """
    from accelerate import Accelerator

    from adapter.backbone import backbone_defaults
    from adapter.model import AnyviewMeter
    from episodes.loader import DatasetStore
    from rigtools.episode import read_episode
    from rigtools.io import check_outside

    from . import vision_cache

    cfg = resolve_image_size(cfg, backbone)
    run = Path(out)
    # a run never lands in the data, the validation data or a backbone folder it reads
    check_outside(run, *(p for p in (data, val_data, backbone) if p is not None and Path(p).is_dir()),
                  what="an input folder (the data or the backbone)")
    settings = {"train": cfg.to_dict(), "backbone": backbone, "data": str(Path(data).resolve()),
                "val_data": None if val_data is None else str(Path(val_data).resolve())}
    if run.exists() and (run / "config.json").is_file():
        try:
            old = json.loads((run / "config.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            old = None
        if not isinstance(old, dict) or "train" not in old:       # e.g. a backbone's Hugging Face config.json
            raise InputError("is a non-empty folder that is not a run; use a new --out", source=run)
        if not resume:
            raise InputError("holds a run already; add --resume to continue it or use a new --out", source=run)
        # a setting added after the run started has its default there
        defaults = TrainConfig().to_dict()
        old_train = {**{k: defaults[k] for k in settings["train"] if k not in old.get("train", {})},
                     **old.get("train", {})}
        if {k: v for k, v in old.items() if k != "train"} != {k: v for k, v in settings.items() if k != "train"} or \
                {k: v for k, v in old_train.items() if k != "steps"} != \
                {k: v for k, v in settings["train"].items() if k != "steps"}:
            raise InputError("was started with other settings (only --steps may change on --resume)",
                             source=run / "config.json")
    elif run.exists() and any(run.iterdir()):
        raise InputError("is a non-empty folder that is not a run; use a new --out", source=run)
    resize = backbone_defaults(backbone).resize   # the frames the backbone is fed everywhere (predict, eval)
    store = DatasetStore(data, image_size=cfg.image_size, resize=resize, cache_dir=cache_dir)
    val_store = store if val_data is None else DatasetStore(val_data, image_size=cfg.image_size, resize=resize,
                                                            cache_dir=cache_dir)
    # Without validation episodes (a first small dataset) training still runs: best/ is then the
    # last step, and the result says so.
    has_val = any(e.labeled for e in val_store.split("val"))

    mp = cfg.mixed_precision
    if mp == "auto":
        mp = "bf16" if torch.cuda.is_available() else "no"
    accelerator = Accelerator(mixed_precision=mp, cpu=not torch.cuda.is_available())
    torch.manual_seed(cfg.seed)
    model = AnyviewMeter(adapter_config(cfg, backbone))
    vision_cache.attach(model)
    if cfg.gradient_checkpointing:
        model.backbone.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    optimizer = torch.optim.AdamW(model.parameter_groups(lr_lora_head=cfg.lr_lora_head, lr_geometry=cfg.lr_geometry),
                                  weight_decay=cfg.weight_decay)
    for g in optimizer.param_groups:
        g["base_lr"] = g["lr"]
    rng = np.random.default_rng([cfg.seed, accelerator.process_index])
    sampler = ClipSampler(store, cfg, rng)            # refuses a split with no labelled training episode
    # labels from episode.json alone (decoding every episode's frames here would be redone in training),
    # and every training episode's views checked before the run folder exists
    episodes = {e.name: read_episode(e.path) for e in sampler.entries}
    few = [n for n, ep in episodes.items() if len(ep.views) < cfg.views]
    if few:
        raise InputError(f"episode {few[0]} has {len(episodes[few[0]].views)} view(s); the {cfg.views}-view preset "
                         f"{cfg.preset} needs {cfg.views}", source=store.root)
    existed = run.exists()
    new_run = not existed or not any(run.iterdir())
    run.mkdir(parents=True, exist_ok=True)
    try:
        return _train_run(cfg, run=run, settings=settings, resume=resume, accelerator=accelerator, model=model,
                          optimizer=optimizer, rng=rng, sampler=sampler, episodes=episodes, val_store=val_store,
                          has_val=has_val, progress=progress)
    except InputError:
        if new_run and not (run / "last").exists():     # refused before a resumable state: leave nothing behind
            import shutil
            shutil.rmtree(run, ignore_errors=True)
            if existed:                                   # the user's empty folder stays
                run.mkdir()
        raise


def _train_run(cfg: TrainConfig, *, run: Path, settings: dict, resume: bool, accelerator, model, optimizer, rng,
               sampler, episodes: dict, val_store, has_val: bool, progress: bool) -> dict:
    """``train``'s loop, once its inputs are checked and its run folder exists."""
    from tqdm import tqdm

    from adapter.checkpoint import save_checkpoint
    from adapter.loss import bin_weights
    from adapter.predict import encode_prompt

    from .evaluate import EvalSpec, evaluate

    main = accelerator.is_main_process
    step, best = (load_resume_state(run, model, optimizer, rng) if resume else (0, {}))
    if resume and best and not (run / "best").is_dir():
        raise InputError("best/ is missing: the run's best checkpoint was removed, so resuming would name one that "
                         "is not there; use a new --out", source=run)
    if step > cfg.steps:
        # the run would be recorded as a shorter one than it is
        raise InputError(f"has trained to step {step} already; --steps {cfg.steps} is fewer (give at least {step} "
                         "to continue it)", source=run)
    if main:
        from rigtools.io import write_text_atomic
        write_text_atomic(run / "config.json", json.dumps(settings, indent=1))
        _truncate_log(run / "log.csv", step)
    model, optimizer = accelerator.prepare(model, optimizer)
    raw = accelerator.unwrap_model(model)

    labels = np.concatenate([episodes[e.name].progress for e in sampler.entries if e.labeled] or [np.zeros(1)])
    weights = bin_weights(torch.from_numpy(labels[np.isfinite(labels)]).float(), raw.centres)
    prompts: dict[str, list[int]] = {}
    spec = EvalSpec(views=cfg.views, pair_with=cfg.pair_with, split="val", exclude_groups=cfg.select_exclude_groups,
                    max_clips=cfg.val_clips)

    def validate() -> dict:
        if not has_val:
            return {"mae": float("nan"), "tau_a": float("nan")}
        m = evaluate(raw, val_store, spec)
        raw.train()
        if not m["clips"]:
            # every validation MAE NaN: best/ would stay the untrained model, with exit 0
            raise InputError(f"has no labelled {cfg.views}-view validation clip for preset {cfg.preset} (split val)",
                             source=val_store.root)
        return m

    writer = None
    if main:
        try:
            from torch.utils.tensorboard import SummaryWriter
            writer = SummaryWriter(str(run / "tb"), purge_step=step)
        except ImportError:  # tensorboard is optional at run time
            writer = None
    log_new = not (run / "log.csv").is_file()
    log_f = open(run / "log.csv", "a", newline="") if main else None
    log = csv.DictWriter(log_f, fieldnames=LOG_FIELDS, restval="") if log_f else None
    if log and log_new:
        log.writeheader()

    if cfg.steps == 0 or (step == 0 and not best):
        if main and not (run / "best").exists():  # the untrained model is the first "best" (R0 for 0 steps)
            m = validate()
            best = {"step": 0, "val_mae": m["mae"] if has_val else None, "val_tau_a": m["tau_a"] if has_val else None}
            save_checkpoint(raw, run / "best", extra={"train": cfg.to_dict(), "best": best})
            if log:
                log.writerow({"step": 0, "loss": "", "grad_norm": "", "val_mae": m["mae"], "val_tau_a": m["tau_a"],
                              "elapsed_s": 0.0, **raw.geometry_norms()})
                log_f.flush()
    t0 = time.time()
    raw.train()
    bar = tqdm(total=cfg.steps, initial=step, desc=f"train {cfg.preset}", unit="step", disable=not (progress and main))
    try:        # closed on an error too, so its one-line message starts a line of its own
        while step < cfg.steps:
            factor = geometry_lr_factor(step, cfg.geometry_warmup_steps)
            for g in optimizer.param_groups:
                if g.get("name") in GEOMETRY_GROUPS:
                    g["lr"] = g["base_lr"] * factor
            batches = [sampler.sample() for _ in range(cfg.clips_per_step)]
            for b in batches:
                if b.task not in prompts:
                    prompts[b.task] = encode_prompt(raw, b.task)
            loss, grad_norm = optimisation_step(model, optimizer, accelerator, batches, [prompts[b.task] for b in batches],
                                                weights, cfg)
            step += 1
            bar.update()
            bar.set_postfix(loss=f"{loss:.4f}")
            row = {"step": step, "loss": loss, "grad_norm": grad_norm, "val_mae": "",
                   "val_tau_a": "", "elapsed_s": round(time.time() - t0, 3)}
            if writer:
                writer.add_scalar("train/loss", row["loss"], step)
                writer.add_scalar("train/grad_norm", row["grad_norm"], step)
            if step % cfg.eval_every == 0 or step == cfg.steps:
                accelerator.wait_for_everyone()
                if main:
                    m = validate()
                    row["val_mae"], row["val_tau_a"] = m["mae"], m["tau_a"]
                    row.update(raw.geometry_norms())
                    if writer:
                        writer.add_scalar("val/mae", m["mae"], step)
                        writer.add_scalar("val/tau_a", m["tau_a"], step)
                    if not best or not has_val or m["mae"] < best["val_mae"]:
                        best = {"step": step, "val_mae": m["mae"] if has_val else None,
                                "val_tau_a": m["tau_a"] if has_val else None}
                        save_checkpoint(raw, run / "best", extra={"train": cfg.to_dict(), "best": best})
            if log:
                log.writerow(row)
            if step % cfg.save_every == 0 or step == cfg.steps:
                accelerator.wait_for_everyone()
                if main:
                    if log_f:
                        log_f.flush()
                        os.fsync(log_f.fileno())
                    save_resume_state(run, raw, optimizer, step=step, best=best, rng=rng)
    finally:
        bar.close()
    if log_f:
        log_f.close()
    if writer:
        writer.close()
    out = {"step": step, "best": best}
    if not has_val:
        out["note"] = (f"{val_store.root} has no labeled validation episodes (split val): trained without "
                       f"validation, best/ is the last step")
    return out
