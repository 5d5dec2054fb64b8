"""The vision-feature cache: the cached model is the uncached one, bit for bit."""

from __future__ import annotations

import torch

from adapter.model import AdapterConfig, AnyviewMeter
from adapter.predict import encode_prompt
from experiments import vision_cache


def _model(**kw):
    return AnyviewMeter(AdapterConfig(backbone="tiny", geometry="patch+qk", attention="block+self-readout",
                                      image_size=64, **kw))


def test_cached_forward_and_gradients_equal_the_uncached_ones():
    torch.manual_seed(0)
    frames, rays = torch.rand(1, 4, 2, 3, 64, 64), torch.randn(1, 4, 2, 4, 6)
    plain, cached = _model(), _model()
    prompt = encode_prompt(plain, "Pick up the red cube.")
    cache = vision_cache.VisionFeatureCache()
    assert vision_cache.attach(cached, cache)
    for mode in ("eval", "train"):  # train: dropout draws the same random numbers with and without the cache
        getattr(plain, mode)()
        getattr(cached, mode)()
        torch.manual_seed(1)
        cached(frames[:, :2], [prompt], rays[:, :2])              # fills half of the images
        for order in (torch.arange(4), torch.tensor([3, 0, 2, 1])):  # hits and misses in other batches
            torch.manual_seed(2)
            a = plain(frames[:, order], [prompt], rays[:, order])
            torch.manual_seed(2)
            b = cached(frames[:, order], [prompt], rays[:, order])
            assert all(torch.equal(a[k], b[k]) for k in a), mode
    assert cache.hits > 0 and cache.misses == 8          # each of the 8 images went through the tower once
    a["progress"].sum().backward()
    b["progress"].sum().backward()
    grads = {n: p.grad for n, p in plain.named_parameters() if p.grad is not None}
    assert grads and all(torch.equal(grads[n], p.grad) for n, p in cached.named_parameters() if n in grads)


def test_another_tower_or_a_trainable_one_is_not_served_from_the_cache():
    cache = vision_cache.VisionFeatureCache()
    a, b = _model(seed=0), _model(seed=5)
    assert vision_cache.attach(a, cache) and vision_cache.attach(b, cache)
    frames, rays = torch.rand(1, 2, 2, 3, 64, 64), torch.randn(1, 2, 2, 4, 6)
    prompt = encode_prompt(a, "x")
    a.eval()
    b.eval()
    a(frames, [prompt], rays)
    b(frames, [prompt], rays)
    assert cache.misses == 8 and cache.hits == 0            # different weights: different keys
    trainable = _model()
    next(trainable.backbone.visual.parameters()).requires_grad = True
    assert not vision_cache.attach(trainable, cache)


def test_the_cache_is_bounded():
    cache = vision_cache.VisionFeatureCache(max_bytes=3 * 16 * 4)
    for i in range(5):
        cache.put(("f", bytes([i])), (torch.zeros(16), ()))
    assert len(cache) == 3 and cache.get(("f", bytes([0]))) is None and cache.get(("f", bytes([4]))) is not None


def test_weights_changed_after_attaching_are_not_served_stale_features():
    cache = vision_cache.VisionFeatureCache()
    model = _model()
    model.eval()
    assert vision_cache.attach(model, cache)
    frames, rays = torch.rand(1, 2, 2, 3, 64, 64), torch.randn(1, 2, 2, 4, 6)
    prompt = encode_prompt(model, "x")
    before = model(frames, [prompt], rays)["progress"]
    with torch.no_grad():
        next(model.backbone.visual.parameters()).mul_(1.5)     # in place, as load_state_dict does
    after = model(frames, [prompt], rays)["progress"]
    plain = _model()
    plain.load_state_dict(model.state_dict())
    plain.eval()
    assert cache.misses == 8 and not torch.equal(before, after)
    assert torch.equal(after, plain(frames, [prompt], rays)["progress"])


def test_the_input_size_is_part_of_the_key():
    """A flat image at 64 x 96 and at 96 x 64 has the same pixel rows (6 tokens each) but other
    position embeddings: the second is not served the first's features."""
    plain, cached = _model(), _model()
    cache = vision_cache.VisionFeatureCache()
    assert vision_cache.attach(cached, cache)
    plain.eval()
    cached.eval()
    prompt = encode_prompt(plain, "x")
    rays = torch.randn(1, 1, 1, 6, 6)
    for hw in ((64, 96), (96, 64)):
        frames = torch.full((1, 1, 1, 3, *hw), 0.5)
        a, b = plain(frames, [prompt], rays), cached(frames, [prompt], rays)
        assert all(torch.equal(a[k], b[k]) for k in a), hw
    assert cache.misses == 2 and cache.hits == 0
