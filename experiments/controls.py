"""Positive controls for the ray paths: tasks whose label cannot be read from the image.

Every sample shows the *same* image (a fixed pattern of bands and two colour halves), seen by a
camera drawn at random; the label in [0.05, 0.95] is a function of that camera's geometry alone:

- ``centre``: only the camera centre differs (same orientation, same intrinsics); the label is
  the centre's height above the robot base (0.4-1.0 m). Ray directions are identical in every
  sample: only the moments ``m = c x d`` carry it.
- ``height``: a camera looking at a fixed point from a height of 0.4-1.0 m with a focal length
  drawn at random (40-60 deg field of view, a nuisance); the label is the height.
- ``focal``: a fixed pose, the field of view 30-70 deg; the label is the field of view
  (directions only; the moments follow them).

An RGB model sees one constant input and can only learn the mean label (MAE 0.225 for a label
uniform over [0.05, 0.95]); a model whose geometry reaches its prediction can fit the label.
``train_control`` trains a tiny random Qwen3-VL (``AdapterConfig(backbone="tiny")``) with the
project's own parameter groups on fresh samples each step and returns its held-out MAE.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

ControlTask = Literal["centre", "height", "focal"]
TARGET = np.array([0.5, 0.0, 0.0])       # the point the cameras look at (robot base frame, m)


@dataclass(frozen=True)
class ControlSpec:
    """One positive-control run.

    Attributes:
        task: which geometry the label is a function of (module docstring).
        geometry: the model's ray paths (``none`` is the RGB reference).
        steps: optimisation steps, ``batch`` fresh samples each.
        lr_lora_head, lr_geometry: the trainer's two learning rates (the demo's by default).
        qk_gain_lr_scale: the Q/K gains' rate over ``lr_geometry`` (None: the model's default).
        image_size: model input (64: 2 x 2 tokens per frame).
        n_test: held-out samples (fixed seed, never trained on).
        seed: model and sampling seed.
    """

    task: ControlTask = "centre"
    geometry: Literal["none", "patch", "qk", "patch+qk"] = "patch"
    steps: int = 120
    batch: int = 8
    lr_lora_head: float = 5e-4
    lr_geometry: float = 2e-3
    qk_gain_lr_scale: float | None = None
    image_size: int = 64
    n_test: int = 48
    seed: int = 0


def control_image(size: int) -> np.ndarray:
    """The one image every sample shows: (3, size, size) float32 in [0, 1]."""
    img = np.zeros((3, size, size), np.float32)
    img[:, :, :] = (np.arange(size) * 4 // size / 3.0)[None, :, None]   # four horizontal bands
    img[0, :, : size // 2] = 1.0                                          # left half red
    return img


def control_camera(task: ControlTask, u: float, nuisance: float, size: int):
    """The camera of a sample with label parameter ``u`` in [0, 1] (and a nuisance in [0, 1]).

    Returns:
        (Camera, T_world_cam (4, 4)).
    """
    from episodes.batteries import look_at, pinhole_for_fov
    from rigtools.se3 import make_transform

    if task == "centre":
        R = look_at(np.array([1.0, 0.0, 0.7]), TARGET)[:3, :3]           # one orientation for all
        return pinhole_for_fov(50.0, size), make_transform(R, np.array([1.0, 0.0, 0.4 + 0.6 * u]))
    if task == "height":
        return pinhole_for_fov(40.0 + 20.0 * nuisance, size), look_at(np.array([1.0, 0.0, 0.4 + 0.6 * u]), TARGET)
    if task == "focal":
        return pinhole_for_fov(30.0 + 40.0 * u, size), look_at(np.array([1.0, 0.0, 0.7]), TARGET)
    raise ValueError(f"unknown control task {task!r}")


def control_samples(task: ControlTask, rng: np.random.Generator, n: int, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` samples: rays (n, 1, 1, N, 6) float32 (the CONTRACT ray format) and labels (n, 1)."""
    from rigtools.rays import camera_token_rays

    u, nuisance = rng.uniform(size=n), rng.uniform(size=n)
    rays = [camera_token_rays(*control_camera(task, float(a), float(b), size), image_size=(size, size))
            for a, b in zip(u, nuisance)]
    return torch.stack(rays)[:, None, None], torch.from_numpy(0.05 + 0.9 * u).float()[:, None]


def train_control(spec: ControlSpec, *, log_every: int = 0) -> dict:
    """Train one control run; returns its held-out MAE and what the geometry parameters did.

    Returns:
        ``{"mae", "mae_mean", "pred_std", "alpha", "encoder_out_norm", "seconds", "curve"}``:
        ``mae_mean`` is the MAE of predicting the held-out mean (what an RGB model can reach),
        ``alpha`` the Q/K adapters' gains, ``encoder_out_norm`` the norm of the ray encoder's
        output layer, ``curve`` (step, held-out MAE) pairs when ``log_every`` > 0.
    """
    from adapter.model import AdapterConfig, AnyviewMeter

    S, B = spec.image_size, spec.batch
    torch.manual_seed(spec.seed)
    model = AnyviewMeter(AdapterConfig(geometry=spec.geometry, image_size=S, seed=spec.seed))
    extra = {} if spec.qk_gain_lr_scale is None else {"qk_gain_lr_scale": spec.qk_gain_lr_scale}
    opt = torch.optim.AdamW(model.parameter_groups(lr_lora_head=spec.lr_lora_head, lr_geometry=spec.lr_geometry,
                                                   **extra), weight_decay=0.01)
    img = torch.from_numpy(control_image(S))
    rng = np.random.default_rng([spec.seed, 1])
    test_rays, test_y = control_samples(spec.task, np.random.default_rng(12345), spec.n_test, S)
    prompt = [1, 2, 3]

    def held_out() -> torch.Tensor:
        model.eval()
        with torch.no_grad():
            p = model(img.expand(spec.n_test, 1, 1, 3, S, S), [prompt] * spec.n_test, test_rays)["progress"]
        model.train()
        return p

    t0, curve = time.time(), []
    model.train()
    trainable = [p for p in model.parameters() if p.requires_grad]
    for step in range(spec.steps):
        rays, y = control_samples(spec.task, rng, B, S)
        out = model(img.expand(B, 1, 1, 3, S, S), [prompt] * B, rays)
        loss = ((out["progress"] - y) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(trainable, 1.0)
        opt.step()
        if log_every and (step + 1) % log_every == 0:
            curve.append((step + 1, float((held_out() - test_y).abs().mean())))
    pred = held_out()
    return {"mae": float((pred - test_y).abs().mean()), "mae_mean": float((test_y - test_y.mean()).abs().mean()),
            "pred_std": float(pred.std()),
            "alpha": [float(a.alpha.detach()) for a in model.qk.values()] if model.qk is not None else [],
            "encoder_out_norm": (float(model.ray_encoder.net[-1].weight.detach().norm())
                                 if model.ray_encoder is not None else math.nan),
            "seconds": time.time() - t0, "curve": curve}
