import pytest
import torch

from adapter.model import QK_GAIN_LR_SCALE, AdapterConfig, AnyviewMeter, bin_centres, patchify

T, V = 3, 2
PROMPT = [[1, 2, 3, 4, 5, 6]]


@pytest.fixture(scope="module")
def inputs():
    g = torch.Generator().manual_seed(0)
    frames = torch.rand(1, T, V, 3, 256, 256, generator=g)
    rays = torch.randn(1, T, V, 64, 6, generator=g)
    return frames, rays


@pytest.fixture(scope="module")
def models():
    cache = {}

    def get(**kw):
        key = tuple(sorted(kw.items()))
        if key not in cache:
            cache[key] = AnyviewMeter(AdapterConfig(inner_attention="eager", **kw)).eval()
        return cache[key]
    return get


def run(model, frames, rays=None, prompt=PROMPT):
    with torch.no_grad():
        return model(frames, prompt, rays)


@pytest.mark.parametrize("attention", ["causal", "block", "block+self-readout"])
def test_geometry_at_init_equals_rgb_exactly(models, inputs, attention):
    frames, rays = inputs
    rgb = run(models(geometry="none", attention=attention), frames)
    geo = run(models(geometry="patch+qk", attention=attention), frames, rays)
    assert torch.equal(rgb["logits"], geo["logits"])


@pytest.mark.parametrize("attention", ["causal", "block", "block+self-readout"])
def test_progress_is_causal(models, inputs, attention):
    """Changing step t+1 (frames and rays) never changes progress at steps <= t."""
    frames, rays = inputs
    model = models(geometry="patch+qk", attention=attention)
    for p in model.parameters():
        if p.requires_grad and p.dim() == 1 and p.numel() == 1:   # wake the Q/K adapters (alpha)
            p.data.fill_(0.5)
    torch.manual_seed(1)
    for p in model.ray_encoder.net[-1].parameters():
        p.data.normal_(0, 0.01)
    base = run(model, frames, rays)["per_view"]
    f2, r2 = frames.clone(), rays.clone()
    f2[:, 2] = torch.rand_like(f2[:, 2])
    r2[:, 2] = torch.randn_like(r2[:, 2])
    changed = run(model, f2, r2)["per_view"]
    assert torch.allclose(base[:, :2], changed[:, :2], atol=1e-6)
    assert not torch.allclose(base[:, 2], changed[:, 2])


def test_cross_view_fusion_depends_on_the_mask(models, inputs):
    """Under block attention view 0's progress token at step t sees view 1's frame at t; under
    token-causal attention it does not (one-directional fusion)."""
    frames, _ = inputs
    f2 = frames.clone()
    f2[:, 1, 1] = torch.rand_like(f2[:, 1, 1])                     # change view 1 at step 1 only
    causal = models(attention="causal")
    a, b = run(causal, frames)["per_view"], run(causal, f2)["per_view"]
    assert torch.allclose(a[:, 1, 0], b[:, 1, 0], atol=1e-6)       # view 0 at t=1 blind to view 1 at t=1
    assert not torch.allclose(a[:, 1, 1], b[:, 1, 1])
    for mode in ("block", "block+self-readout"):
        m = models(attention=mode)
        a, b = run(m, frames)["per_view"], run(m, f2)["per_view"]
        assert not torch.allclose(a[:, 1, 0], b[:, 1, 0])          # now it sees it
        assert torch.allclose(a[:, 0], b[:, 0], atol=1e-6)         # and step 0 still does not


def test_only_lora_head_and_geometry_train(models):
    m = models(geometry="patch+qk", attention="block+self-readout")
    names = [n for n, p in m.named_parameters() if p.requires_grad]
    assert names and all(("lora_" in n) or n.startswith(("head.", "ray_encoder.", "qk.")) for n in names)
    counts = m.parameter_counts()
    assert counts["trainable"] == counts["lora"] + counts["head"] + counts["geometry"]
    groups = m.parameter_groups()
    assert [(g["name"], g["lr"]) for g in groups] == [("lora+head", 2e-5), ("geometry", 3e-4), ("qk-gain", 3e-4 * QK_GAIN_LR_SCALE)]


def test_4b_parameter_counts_match_the_paper():
    m = AnyviewMeter(AdapterConfig(backbone="qwen3-vl-4b", geometry="patch+qk", attention="block+self-readout"),
                     meta=True)
    c = m.parameter_counts()
    assert c["lora"] == 66_060_288 and c["head"] == 3_293_450
    assert abs(c["geometry"] - 5.04e6) / 5.04e6 < 0.01


def test_bin_centres_and_patch_order():
    assert torch.allclose(bin_centres("paper"), (torch.arange(10) + 0.5) / 10)
    assert torch.allclose(bin_centres("robometer"), torch.linspace(0, 1, 10))
    # patch rows follow the 8 x 8 token grid: merged group (i, j) covers pixels rows 32i.., cols 32j..
    img = torch.zeros(1, 3, 256, 256)
    img[0, :, 64:96, 160:192] = 1.0                                 # token (2, 5)
    rows = patchify(img).reshape(64, 4, -1)                         # (tokens, 2x2 patches, values)
    hot = torch.nonzero(rows.sum(dim=(1, 2))).reshape(-1)
    assert hot.tolist() == [2 * 8 + 5]


def test_patch_order_of_a_finer_patch_keeps_the_token_grid():
    # patch 8 merged 4 x 4: the same 32 px token grid (the rays' stride) as patch 16 merged 2 x 2
    img = torch.zeros(1, 3, 256, 256)
    img[0, :, 64:96, 160:192] = 1.0                                 # token (2, 5)
    rows = patchify(img, patch=8, merge=4).reshape(64, 16, -1)       # (tokens, 4x4 patches, values)
    hot = torch.nonzero(rows.sum(dim=(1, 2))).reshape(-1)
    assert hot.tolist() == [2 * 8 + 5]
    assert rows.shape[-1] == 3 * 2 * 8 * 8


def test_a_tower_whose_patch_misses_the_token_stride_is_refused(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    from pretrain_base import init_random_base

    folder = init_random_base(tmp_path / "bad", vision={"patch_size": 8, "spatial_merge_size": 2}, seed=0)
    with pytest.raises(ValueError, match="token stride 32"):
        AnyviewMeter(AdapterConfig(backbone=str(folder), use_lora=False))


def test_a_random_base_with_language_model_overrides_builds_and_scores(tmp_path):
    """``init_random_base(text=...)``: the overrides reach the saved config, the folder records them
    (a different override is a different base), and the adapter builds and scores a frame from it."""
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    from pretrain_base import init_random_base

    text = {"num_attention_heads": 8, "num_key_value_heads": 4, "head_dim": 32,
            "rope_parameters": {"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [6, 5, 5],
                                "mrope_interleaved": True}}
    folder = init_random_base(tmp_path / "heads8", vision={}, seed=0, text=text)
    cfg = json.loads((folder / "config.json").read_text())["text_config"]
    assert (cfg["num_attention_heads"], cfg["head_dim"]) == (8, 32)
    assert json.loads((folder / "anyview_base.json").read_text())["text"] == text
    plain = init_random_base(tmp_path / "heads8", vision={}, seed=0)          # not the same base: rebuilt
    assert json.loads((plain / "config.json").read_text())["text_config"]["num_attention_heads"] == 4
    model = AnyviewMeter(AdapterConfig(backbone=str(init_random_base(tmp_path / "h8", vision={}, seed=0, text=text)),
                                       use_lora=False, image_size=64))
    out = model(torch.rand(1, 1, 1, 3, 64, 64), [[1, 2, 3]])
    assert out["progress"].shape == (1, 1) and torch.isfinite(out["progress"]).all()
