"""Training presets named after the paper, and YAML overrides.

- ``r0``: the original checkpoint, no training (a run of 0 steps whose ``best/`` is the base).
- ``r1``: RGB LoRA, one view, token-causal mask (12k steps).
- ``p1-single``: patch rays, one view (12k).
- ``p1``: patch + Q/K rays, joint views, synchronous block attention with the self-readout mask,
  last-view readout (24k).
- Table III ablation arms (joint two-view): ``abl-a`` RGB, causal, mean readout (12k);
  ``abl-b`` + patch and Q/K rays (24k); ``abl-c`` block attention, last-view readout (24k);
  ``abl-d`` + self-readout (== p1).
- Table IV ray-path arms (block + self-readout, two views, 24k): ``rays-none``, ``rays-patch``,
  ``rays-qk``, ``rays-both`` (== p1).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Literal

import yaml

from rigtools.errors import InputError
from rigtools.io import load_yaml
from rigtools.rays import TOKEN_STRIDE_PX


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs besides its data (all overridable from YAML).

    Attributes:
        preset: preset name it started from.
        geometry / attention / readout: the adapter (adapter.model.AdapterConfig).
        views: 1 (one camera per step) or 2 (two synchronized cameras per step).
        pair_with: camera group always used as the second view of a two-view step (the paper's
            canonical camera), or None for two views drawn at random.
        steps: optimisation steps (one clip per step).
        frames_per_step: frames drawn from the 32-frame clip per step (5 sim, 4 real).
        clips_per_step: clips whose gradients are averaged per step (the paper: 1; more for small
            models, whose one-clip gradients are too noisy to learn from the image).
        augment: ``none`` | ``real`` (reverse / freeze / step-back, labels follow the frames).
        lr_lora_head, lr_geometry, weight_decay, grad_clip: AdamW settings of the paper.
        ray_offset_scale: ``AdapterConfig.ray_offset_scale`` of the model trained (1: as before).
        geometry_warmup_steps: the geometry groups' rates (ray encoder, Q/K adapters and their
            gains) rise linearly from 0 over these first steps (0: from the start). Tried against
            the demo's P1 staying on the early plateau in some seeds, it did not help (a smaller
            ``ray_offset_scale`` did; bench/RESULTS.md "rays in the demo").
        eval_every / save_every: validation and resume-checkpoint intervals (steps).
        select_exclude_groups: camera groups never used for model selection (changed FOV).
        val_clips: at most this many validation clips per evaluation (all when 0).
        gradient_checkpointing: recompute decoder activations in backward (saves memory).
        mixed_precision: ``auto`` (bf16 on GPU, fp32 on CPU), ``no`` or ``bf16``.
        consistency_weight: weight of the single-view consistency term (0 in the paper).
        objective: ``paper`` (CE over bins + 0.5 MSE, bin-frequency weights) or ``mse`` (squared
            error of the expected progress alone, unweighted: what pretrains the tiny base, and
            what keeps a few hundred CPU steps calibrated, see bench/RESULTS.md).
        seed: data-order and initialisation seed.
    """

    preset: str = "r1"
    geometry: Literal["none", "patch", "qk", "patch+qk"] = "none"
    attention: Literal["causal", "block", "block+self-readout"] = "causal"
    readout: Literal["last", "mean"] = "last"
    views: int = 1
    pair_with: str | None = "canonical"
    steps: int = 12000
    frames_per_step: int = 5
    clips_per_step: int = 1
    augment: Literal["none", "real"] = "none"
    lr_lora_head: float = 2e-5
    lr_geometry: float = 3e-4
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    geometry_warmup_steps: int = 0
    ray_offset_scale: float = 1.0
    eval_every: int = 500
    save_every: int = 100
    select_exclude_groups: tuple[str, ...] = ("changed-fov",)
    val_clips: int = 0
    gradient_checkpointing: bool = False
    mixed_precision: Literal["auto", "no", "bf16"] = "auto"
    consistency_weight: float = 0.0
    objective: Literal["paper", "mse"] = "paper"
    # square model input (px); 0: the backbone's, resolved when training starts (a project base's pretraining
    # size, 128 for tiny-base; else AdapterConfig's 256)
    image_size: int = 0
    seed: int = 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["select_exclude_groups"] = list(self.select_exclude_groups)
        return d


_JOINT = dict(views=2)
PRESETS: dict[str, TrainConfig] = {
    "r0": TrainConfig(preset="r0", steps=0),
    "r1": TrainConfig(preset="r1", steps=12000),
    "p1-single": TrainConfig(preset="p1-single", geometry="patch", steps=12000),
    "p1": TrainConfig(preset="p1", geometry="patch+qk", attention="block+self-readout", readout="last", steps=24000,
                      **_JOINT),
    "abl-a": TrainConfig(preset="abl-a", attention="causal", readout="mean", steps=12000, **_JOINT),
    "abl-b": TrainConfig(preset="abl-b", geometry="patch+qk", attention="causal", readout="mean", steps=24000, **_JOINT),
    "abl-c": TrainConfig(preset="abl-c", geometry="patch+qk", attention="block", readout="last", steps=24000, **_JOINT),
    "abl-d": TrainConfig(preset="abl-d", geometry="patch+qk", attention="block+self-readout", readout="last",
                         steps=24000, **_JOINT),
    "rays-none": TrainConfig(preset="rays-none", attention="block+self-readout", steps=24000, **_JOINT),
    "rays-patch": TrainConfig(preset="rays-patch", geometry="patch", attention="block+self-readout", steps=24000,
                              **_JOINT),
    "rays-qk": TrainConfig(preset="rays-qk", geometry="qk", attention="block+self-readout", steps=24000, **_JOINT),
    "rays-both": TrainConfig(preset="rays-both", geometry="patch+qk", attention="block+self-readout", steps=24000,
                             **_JOINT),
}


def preset(name: str) -> TrainConfig:
    if name not in PRESETS:
        raise InputError(f"unknown preset '{name}' (known: {', '.join(PRESETS)})", key="--preset")
    return PRESETS[name]


_EXP_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def with_overrides(config: TrainConfig, overrides: dict, *, source: str | Path | None = None) -> TrainConfig:
    """Apply a mapping of settings (from YAML); unknown keys and wrong types are InputErrors."""
    known = {f.name: f for f in fields(TrainConfig)}
    out = {}
    for k, v in overrides.items():
        if k not in known:
            raise InputError(f"unknown setting (known: {', '.join(known)})", source=source, key=k)
        cur = getattr(config, k)
        if isinstance(cur, bool):
            ok = isinstance(v, bool)
        elif isinstance(cur, int) and not isinstance(cur, bool):
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif isinstance(cur, float):
            if isinstance(v, str) and _EXP_FLOAT.fullmatch(v.strip()):
                v = float(v)  # YAML 1.1 (PyYAML) reads 3e-4, without a dot, as a string
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            v = float(v) if ok else v
        elif isinstance(cur, tuple):
            ok = isinstance(v, list)
            v = tuple(v) if ok else v
        else:
            ok = v is None or isinstance(v, str)
        if not ok:
            raise InputError(f"has the wrong type ({type(v).__name__})", source=source, key=k)
        out[k] = v
    cfg = replace(config, **out)
    _check(cfg, source)
    return cfg


def _check(cfg: TrainConfig, source) -> None:
    choices = {"geometry": ("none", "patch", "qk", "patch+qk"), "attention": ("causal", "block", "block+self-readout"),
               "readout": ("last", "mean"), "augment": ("none", "real"), "mixed_precision": ("auto", "no", "bf16"),
               "objective": ("paper", "mse")}
    for k, allowed in choices.items():
        if getattr(cfg, k) not in allowed:
            raise InputError(f"must be one of {', '.join(allowed)}", source=source, key=k)
    if cfg.views not in (1, 2):
        raise InputError("must be 1 or 2", source=source, key="views")
    for k in ("steps", "frames_per_step", "clips_per_step", "eval_every", "save_every", "val_clips", "image_size",
              "geometry_warmup_steps", "seed"):
        low = 0 if k in ("steps", "val_clips", "image_size", "geometry_warmup_steps", "seed") else 1
        if getattr(cfg, k) < low:
            raise InputError(f"must be at least {low}, got {getattr(cfg, k)}", source=source, key=k)
    if cfg.image_size and cfg.image_size % TOKEN_STRIDE_PX:
        raise InputError(f"must be a multiple of {TOKEN_STRIDE_PX} px (or 0: the backbone's), got {cfg.image_size}",
                         source=source, key="image_size")
    # a NaN or negative rate trained a NaN model, or climbed the loss, with exit 0
    for k, positive in (("lr_lora_head", True), ("lr_geometry", True), ("grad_clip", True), ("ray_offset_scale", True),
                        ("weight_decay", False), ("consistency_weight", False)):
        v = getattr(cfg, k)
        if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
            raise InputError(f"must be a finite number {'> 0' if positive else '>= 0'}, got {v}", source=source, key=k)


def load_config(preset_name: str, path: str | Path | None = None, **cli: object) -> TrainConfig:
    """A preset, then a YAML file's overrides, then command-line ones (None values skipped)."""
    cfg = preset(preset_name)
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise InputError("file not found", source=p)
        try:
            data = load_yaml(p.read_text()) or {}
        except yaml.YAMLError as exc:
            raise InputError(f"invalid YAML: {str(exc).splitlines()[0]}", source=p) from None
        if not isinstance(data, dict):
            raise InputError("must be a mapping of settings", source=p)
        cfg = with_overrides(cfg, data, source=p)
    cli = {k: v for k, v in cli.items() if v is not None}
    return with_overrides(cfg, cli) if cli else cfg
