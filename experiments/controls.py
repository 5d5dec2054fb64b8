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
- ``image`` (the opposite, and the demo's situation): one fixed camera, the label is the column
  of a bar drawn in the image. The rays carry no information about the label, so what a model
  learns about them is incidental; ``perturbations`` then measures how a calibration error moves
  such a model.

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

ControlTask = Literal["centre", "height", "focal", "image"]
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


def control_image(size: int, *, u: float | None = None) -> np.ndarray:
    """The image of a sample: (3, size, size) float32 in [0, 1].

    Four horizontal bands and a red left half, the same for every camera task (``u`` None); for
    the ``image`` task a white bar whose column is ``u`` in [0, 1] is drawn over them.
    """
    img = np.zeros((3, size, size), np.float32)
    img[:, :, :] = (np.arange(size) * 4 // size / 3.0)[None, :, None]   # four horizontal bands
    img[0, :, : size // 2] = 1.0                                          # left half red
    if u is not None:
        x = int(round(u * (size - size // 8)))
        img[:, :, x:x + size // 8] = 1.0
    return img


def control_camera(task: ControlTask, *, u: float, nuisance: float, size: int):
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
    if task == "image":
        return pinhole_for_fov(50.0, size), look_at(np.array([1.0, 0.0, 0.7]), TARGET)
    raise ValueError(f"unknown control task {task!r}")


def control_samples(task: ControlTask, *, rng: np.random.Generator, n: int, size: int,
                    perturb=None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``n`` samples.

    Args:
        perturb: optional ``experiments.sweep.perturbation_fn`` result applied to every camera
            (a calibration error: the image and label stay, the rays change).

    Returns:
        frames (n, 1, 1, 3, size, size), rays (n, 1, 1, N, 6) float32 (the CONTRACT ray format),
        labels (n, 1).
    """
    from rigtools.rays import camera_token_rays

    u, nuisance = rng.uniform(size=n), rng.uniform(size=n)
    rays = []
    for a, b in zip(u, nuisance):
        cam, T = control_camera(task, u=float(a), nuisance=float(b), size=size)
        if perturb is not None:
            cam, T = perturb("control", cam, T[None])
            T = T[0]
        rays.append(camera_token_rays(cam, T, image_size=(size, size)))
    imgs = [control_image(size, u=float(a) if task == "image" else None) for a in u]
    frames = torch.from_numpy(np.stack(imgs))[:, None, None]
    return frames, torch.stack(rays)[:, None, None], torch.from_numpy(0.05 + 0.9 * u).float()[:, None]


def train_control(spec: ControlSpec, *, log_every: int = 0,
                  perturbations: tuple[tuple[str, float], ...] = ()) -> dict:
    """Train one control run; returns its held-out MAE and what the geometry parameters did.

    Args:
        log_every: record the held-out MAE every this many steps (0: only at the end).
        perturbations: (kind, magnitude) calibration errors (``experiments.sweep`` kinds) under
            which the trained model is evaluated again on the held-out samples (3 seeds each).

    Returns:
        ``{"mae", "mae_mean", "pred_std", "alpha", "encoder_out_norm", "seconds", "curve",
        "perturbed"}``: ``mae_mean`` is the MAE of predicting the held-out mean (what an RGB
        model can reach on a camera task), ``alpha`` the Q/K adapters' gains, ``encoder_out_norm``
        the norm of the ray encoder's output layer, ``curve`` (step, held-out MAE) pairs,
        ``perturbed`` ``{"kind=magnitude": mean held-out MAE over 3 error directions}``.
    """
    from adapter.model import AdapterConfig, AnyviewMeter

    from .sweep import perturbation_fn

    S, B = spec.image_size, spec.batch
    torch.manual_seed(spec.seed)
    model = AnyviewMeter(AdapterConfig(geometry=spec.geometry, image_size=S, seed=spec.seed))
    extra = {} if spec.qk_gain_lr_scale is None else {"qk_gain_lr_scale": spec.qk_gain_lr_scale}
    opt = torch.optim.AdamW(model.parameter_groups(lr_lora_head=spec.lr_lora_head, lr_geometry=spec.lr_geometry,
                                                   **extra), weight_decay=0.01)
    rng = np.random.default_rng([spec.seed, 1])
    prompt = [1, 2, 3]

    def held_out(perturb=None) -> tuple[torch.Tensor, torch.Tensor]:
        frames, rays, y = control_samples(spec.task, rng=np.random.default_rng(12345), n=spec.n_test, size=S,
                                          perturb=perturb)
        model.eval()
        with torch.no_grad():
            p = model(frames, [prompt] * spec.n_test, rays)["progress"]
        model.train()
        return p, y

    t0, curve = time.time(), []
    model.train()
    trainable = [p for p in model.parameters() if p.requires_grad]
    for step in range(spec.steps):
        frames, rays, y = control_samples(spec.task, rng=rng, n=B, size=S)
        out = model(frames, [prompt] * B, rays)
        loss = ((out["progress"] - y) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(trainable, 1.0)
        opt.step()
        if log_every and (step + 1) % log_every == 0:
            p, y_t = held_out()
            curve.append((step + 1, float((p - y_t).abs().mean())))
    seconds = time.time() - t0
    pred, test_y = held_out()
    perturbed = {}
    for kind, mag in perturbations:
        maes = [float((held_out(perturbation_fn(kind, mag, seed))[0] - test_y).abs().mean()) for seed in range(3)]
        perturbed[f"{kind}={mag:g}"] = float(np.mean(maes))
    return {"mae": float((pred - test_y).abs().mean()), "mae_mean": float((test_y - test_y.mean()).abs().mean()),
            "pred_std": float(pred.std()),
            "alpha": [float(a.alpha.detach()) for a in model.qk.values()] if model.qk is not None else [],
            "encoder_out_norm": (float(model.ray_encoder.net[-1].weight.detach().norm())
                                 if model.ray_encoder is not None else math.nan),
            "seconds": seconds, "curve": curve, "perturbed": perturbed}
