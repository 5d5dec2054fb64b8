import pytest
import torch

from adapter.model import AdapterConfig, AnyviewMeter
from adapter.stream import StreamingScorer


def _wake(model, alpha: float):
    """Non-zero geometry (Q/K gains, ray encoder output), so the comparison covers it."""
    with torch.no_grad():
        if model.qk is not None:
            for a in model.qk.values():
                a.alpha.fill_(alpha)
        model.ray_encoder.net[-1].weight.normal_(0, 0.02)


def _stream_equals_offline(model, prompt, frames, rays, **kwargs):
    """Offline forward of frames (1, T, V, 3, H, W) and the stream step by step agree; returns the offline output."""
    T, V = frames.shape[1:3]
    with torch.no_grad():
        offline = model(frames, [prompt], rays)
    stream = StreamingScorer(model, prompt, n_views=V, **kwargs)
    online = [stream.step(frames[0, t], rays[0, t]) for t in range(T)]
    assert torch.allclose(torch.tensor([o["progress"] for o in online]), offline["progress"][0], atol=1e-5)
    assert torch.allclose(torch.tensor([o["per_view"] for o in online]), offline["per_view"][0], atol=1e-5)
    return offline


def test_streaming_equals_offline():
    model = AnyviewMeter(AdapterConfig(geometry="patch+qk", attention="block+self-readout",
                                       inner_attention="eager")).eval()
    _wake(model, 0.7)
    g = torch.Generator().manual_seed(0)
    T, V = 3, 2
    frames = torch.rand(1, T, V, 3, 256, 256, generator=g)
    rays = torch.randn(1, T, V, 64, 6, generator=g)
    _stream_equals_offline(model, [7, 8, 9, 10], frames, rays)


def test_streaming_equals_offline_with_a_finer_patch(tmp_path):
    # the ``fine`` vision preset (8 px patches merged 4 x 4) through both paths, with rays
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    from pretrain_base import VISION_PRESETS, init_random_base

    folder = init_random_base(tmp_path / "fine", vision=VISION_PRESETS["fine"], seed=0)
    model = AnyviewMeter(AdapterConfig(backbone=str(folder), use_lora=False, geometry="patch",
                                       attention="block", inner_attention="eager")).eval()
    _wake(model, 0.0)
    assert (model.patch_px, model.merge) == (8, 4)
    g = torch.Generator().manual_seed(1)
    frames = torch.rand(1, 2, 2, 3, 128, 128, generator=g)
    rays = torch.randn(1, 2, 2, 16, 6, generator=g)
    _stream_equals_offline(model, [7, 8, 9], frames, rays, image_size=(128, 128))


def test_streaming_equals_offline_with_per_frame_labels():
    # Robometer's sequence: a text label before every frame after the first (PromptIds), two views
    from adapter.sequence import PromptIds

    model = AnyviewMeter(AdapterConfig(geometry="patch+qk", attention="block", inner_attention="eager")).eval()
    _wake(model, 0.5)
    g = torch.Generator().manual_seed(2)
    T, V = 3, 2
    frames = torch.rand(1, T, V, 3, 128, 128, generator=g)
    rays = torch.randn(1, T, V, 16, 6, generator=g)
    prompt = PromptIds((7, 8, 9), tuple((20 + k, 30 + k, 40) for k in range(T * V)))
    offline = _stream_equals_offline(model, prompt, frames, rays, image_size=(128, 128))
    # the labels matter: without them the same frames score otherwise
    with torch.no_grad():
        plain = model(frames, [[7, 8, 9]], rays)
    assert not torch.allclose(plain["progress"], offline["progress"], atol=1e-4)
    short = StreamingScorer(model, PromptIds((7,), ((1,),)), n_views=V, image_size=(128, 128))
    short.step(frames[0, 0], rays[0, 0])
    with pytest.raises(ValueError, match="labels for 2 frames"):
        short.step(frames[0, 1], rays[0, 1])


def test_streaming_equals_offline_with_per_step_labels():
    # the labelled byte prompt (encode_prompt's ``labelled`` form): labels per time step, two views
    from adapter.predict import encode_prompt

    model = AnyviewMeter(AdapterConfig(geometry="patch+qk", attention="block+self-readout",
                                       inner_attention="eager")).eval()
    _wake(model, 0.5)
    prompt = encode_prompt(model, "pick the cube", sequence="labelled")
    assert prompt.per_step and bytes(prompt.labels[0]) == b"Frame 2: "
    assert list(prompt.prompt) == encode_prompt(model, "pick the cube", sequence="short")
    g = torch.Generator().manual_seed(3)
    T, V = 3, 2
    frames = torch.rand(1, T, V, 3, 128, 128, generator=g)
    rays = torch.randn(1, T, V, 16, 6, generator=g)
    offline = _stream_equals_offline(model, prompt, frames, rays, image_size=(128, 128))
    with torch.no_grad():
        plain = model(frames, [list(prompt.prompt)], rays)
    assert torch.allclose(plain["progress"][0, 0], offline["progress"][0, 0], atol=1e-6)   # no label before step 1
    assert not torch.allclose(plain["progress"][0, 1:], offline["progress"][0, 1:], atol=1e-4)
