"""Positive controls: the label is a function of the camera alone (the image is the same in every
sample), so the ray paths must learn it and an RGB model cannot (experiments.controls)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from adapter.model import QK_GAIN_LR_SCALE, AdapterConfig, AnyviewMeter
from experiments.controls import ControlSpec, control_samples, train_control

STEPS = 100


def test_centre_control_differs_only_in_the_moments():
    frames, rays, y = control_samples("centre", rng=np.random.default_rng(0), n=4, size=64)
    assert frames.shape == (4, 1, 1, 3, 64, 64) and rays.shape == (4, 1, 1, 4, 6) and y.shape == (4, 1)
    assert bool((frames == frames[:1]).all())                                                 # one image
    torch.testing.assert_close(rays[..., :3], rays[:1, ..., :3].expand_as(rays[..., :3]))   # same directions
    assert (rays[1:, ..., 3:] - rays[:1, ..., 3:]).abs().amax() > 0.05                      # moments differ
    assert float(y.min()) >= 0.05 and float(y.max()) <= 0.95


def test_rgb_cannot_learn_the_camera_control():
    r = train_control(ControlSpec(task="centre", geometry="none", steps=30))   # a constant input: no steps help
    assert r["mae"] > 0.9 * r["mae_mean"] and r["pred_std"] < 0.01


@pytest.mark.parametrize("geometry,steps", [("patch", STEPS), ("qk", 150)])
def test_each_ray_path_learns_the_camera_centre(geometry, steps):
    # the Q/K path starts later (its gains open first): held-out MAE 0.11 at step 100, 0.03 at 150
    r = train_control(ControlSpec(task="centre", geometry=geometry, steps=steps, lr_geometry=5e-3))
    assert r["mae"] < 0.5 * r["mae_mean"], r


def test_both_paths_learn_the_height_under_a_focal_nuisance():
    r = train_control(ControlSpec(task="height", geometry="patch+qk", steps=STEPS, lr_geometry=5e-3))
    assert r["mae"] < 0.5 * r["mae_mean"], r


def test_qk_gains_have_their_own_rate_without_decay():
    model = AnyviewMeter(AdapterConfig(geometry="patch+qk", image_size=64))
    groups = {g["name"]: g for g in model.parameter_groups(lr_lora_head=1e-4, lr_geometry=2e-3)}
    assert groups["qk-gain"]["lr"] == pytest.approx(2e-3 * QK_GAIN_LR_SCALE) and groups["qk-gain"]["weight_decay"] == 0
    assert {id(p) for p in groups["qk-gain"]["params"]} == {id(a.alpha) for a in model.qk.values()}
    every = [id(p) for g in groups.values() for p in g["params"]]
    assert len(every) == len(set(every)) == sum(1 for p in model.parameters() if p.requires_grad)
    rgb = AnyviewMeter(AdapterConfig(geometry="none", image_size=64))
    assert [g["name"] for g in rgb.parameter_groups()] == ["lora+head"]


def test_a_calibration_error_changes_the_rays_only():
    from experiments.sweep import perturbation_fn

    clean = control_samples("image", rng=np.random.default_rng(1), n=3, size=64)
    moved = control_samples("image", rng=np.random.default_rng(1), n=3, size=64,
                            perturb=perturbation_fn("trans_mm", 200.0, 0))
    assert bool((clean[0] == moved[0]).all()) and bool((clean[2] == moved[2]).all())
    assert (clean[0][0] - clean[0][1]).abs().amax() > 0.5                   # the bar moves with the label
    torch.testing.assert_close(moved[1][..., :3], clean[1][..., :3])        # a translation keeps directions
    dm = (moved[1][..., 3:] - clean[1][..., 3:]).norm(dim=-1)
    assert float(dm.max()) <= 0.2 + 1e-6 and float(dm.max()) > 0.05          # |dm| = |delta x d| <= 200 mm
