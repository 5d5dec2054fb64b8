"""Gradient checkpointing (TrainConfig.gradient_checkpointing) recomputes, never changes, gradients."""

from __future__ import annotations

import torch

from adapter.model import AdapterConfig, AnyviewMeter


def _grads(model, frames, rays):
    torch.manual_seed(1)  # same dropout masks in both runs (the recompute replays the RNG state)
    model.zero_grad()
    out = model(frames, [[1, 2, 3]], rays)
    out["progress"].sum().backward()
    return {n: p.grad.clone() for n, p in model.named_parameters() if p.requires_grad and p.grad is not None}


def test_checkpointed_gradients_equal_plain_ones():
    torch.manual_seed(0)
    model = AnyviewMeter(AdapterConfig(geometry="patch+qk", attention="block+self-readout", image_size=64))
    with torch.no_grad():  # move off the zero init so every trainable tensor gets a gradient
        for p in model.parameters():
            if p.requires_grad:
                p.add_(0.01 * torch.randn_like(p))
    frames, rays = torch.rand(1, 3, 2, 3, 64, 64), torch.randn(1, 3, 2, 4, 6)
    model.train()
    plain = _grads(model, frames, rays)
    model.backbone.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    assert model.backbone.is_gradient_checkpointing
    ckpt = _grads(model, frames, rays)
    assert plain.keys() == ckpt.keys() and len(plain) > 10
    assert any("lora_" in n for n in plain) and any("qk." in n for n in plain)
    for n in plain:
        torch.testing.assert_close(ckpt[n], plain[n], rtol=0, atol=1e-6, msg=n)
