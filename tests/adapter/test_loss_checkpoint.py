import numpy as np
import pytest
import torch

from adapter.checkpoint import load_checkpoint, save_checkpoint
from adapter.loss import bin_weights, objective_terms, progress_loss, soft_targets
from adapter.model import AdapterConfig, AnyviewMeter, bin_centres
from rigtools.errors import InputError

C = bin_centres("paper")


def test_soft_targets_split_between_two_nearest_centres():
    q = soft_targets(torch.tensor([0.0, 0.05, 0.1, 0.42, 0.95, 1.0]), C)
    assert torch.allclose(q.sum(-1), torch.ones(6))
    assert q[0, 0] == 1 and q[1, 0] == 1 and q[4, 9] == 1 and q[5, 9] == 1   # ends: all mass on the end bin
    assert torch.allclose(q[2, :2], torch.tensor([0.5, 0.5]))
    assert torch.allclose(q[3, 3:5], torch.tensor([0.3, 0.7]))               # 0.42 between 0.35 and 0.45
    assert torch.allclose(q @ C, torch.tensor([0.05, 0.05, 0.1, 0.42, 0.95, 0.95]))


def test_loss_ignores_unlabeled_and_weights_rare_bins():
    probs = torch.full((2, 3, 10), 0.1)
    target = torch.tensor([[0.1, 0.5, 0.9], [0.3, 0.3, 0.3]])
    labeled = torch.tensor([[True, True, True], [False, False, False]])
    pred = probs @ C
    l1 = progress_loss(probs, pred, target, labeled, C)
    target2 = target.clone()
    target2[1] = 0.9                                                           # unlabeled targets are ignored
    assert torch.equal(l1, progress_loss(probs, pred, target2, labeled, C))
    expect = (-(torch.log(torch.tensor(0.1)))) + 0.5 * ((0.5 - target[0]) ** 2).mean()
    assert torch.allclose(l1, expect)
    w = bin_weights(torch.tensor([0.05] * 9 + [0.95]), C)
    assert w[9] > w[0]
    none = progress_loss(probs.requires_grad_(), pred, target, torch.zeros(2, 3, dtype=torch.bool), C)
    assert none.item() == 0.0 and none.requires_grad
    mse = progress_loss(probs, pred, target, labeled, C, ce_weight=0.0, mse_weight=1.0)   # plain regression
    assert torch.allclose(mse, ((0.5 - target[0]) ** 2).mean())


def test_named_objectives_weight_the_two_terms():
    w = torch.tensor([2.0, 0.5])
    assert objective_terms("paper", w) == dict(bin_weight=w, ce_weight=1.0, mse_weight=0.5)
    assert objective_terms("ce", w) == dict(bin_weight=None, ce_weight=1.0, mse_weight=0.5)   # paper's, unweighted
    assert objective_terms("mse", w) == dict(bin_weight=None, ce_weight=0.0, mse_weight=1.0)
    with pytest.raises(ValueError, match="paper, mse or ce"):
        objective_terms("huber", w)


def test_checkpoint_round_trip(tmp_path):
    cfg = AdapterConfig(geometry="patch+qk", attention="block+self-readout", inner_attention="eager")
    m = AnyviewMeter(cfg).eval()
    torch.manual_seed(3)
    for p in m.parameters():
        if p.requires_grad:
            p.data.add_(torch.randn_like(p) * 0.01)
    save_checkpoint(m, tmp_path / "ckpt")
    assert sorted(f.name for f in (tmp_path / "ckpt").iterdir()) == ["adapter.safetensors", "adapter_config.json"]
    back = load_checkpoint(tmp_path / "ckpt").eval()
    frames, rays = torch.rand(1, 2, 2, 3, 256, 256), torch.randn(1, 2, 2, 64, 6)
    with torch.no_grad():
        assert torch.equal(m(frames, [[1, 2]], rays)["logits"], back(frames, [[1, 2]], rays)["logits"])
    with pytest.raises(InputError, match="not an adapter checkpoint"):
        load_checkpoint(tmp_path)


def test_ray_offset_scale_scales_the_patch_offsets_and_old_checkpoints_read_1(tmp_path):
    import json

    from adapter.geometry import RayEncoder

    torch.manual_seed(0)
    full, tenth = RayEncoder(32, 16), RayEncoder(32, 16, scale=0.1)
    tenth.load_state_dict(full.state_dict())
    for p in full.net[-1].parameters():          # move the zero-initialised output off zero
        p.data.normal_()
    tenth.load_state_dict(full.state_dict())
    rays = torch.randn(5, 6)
    assert torch.allclose(tenth(rays), 0.1 * full(rays), atol=1e-7)
    # saved with the model; a checkpoint written before the setting existed reads 1
    m = AnyviewMeter(AdapterConfig(geometry="patch", ray_offset_scale=0.1))
    save_checkpoint(m, tmp_path / "ckpt")
    assert load_checkpoint(tmp_path / "ckpt").ray_encoder.scale == 0.1
    cfg_path = tmp_path / "ckpt" / "adapter_config.json"
    meta = json.loads(cfg_path.read_text())
    (meta.get("config", meta)).pop("ray_offset_scale")
    cfg_path.write_text(json.dumps(meta))
    assert load_checkpoint(tmp_path / "ckpt").ray_encoder.scale == 1.0


def test_a_tiny_checkpoint_records_its_backbone_fingerprint_and_one_without_it_still_loads(tmp_path):
    """The tiny backbone is rebuilt from its seed on load: its checkpoint records a digest of the
    frozen weights (LoRA left out); a checkpoint written before the digest existed loads as before."""
    import json

    from adapter.backbone import build_backbone
    from adapter.checkpoint import FINGERPRINT_KEY, FINGERPRINT_RTOL, backbone_fingerprint

    m = AnyviewMeter(AdapterConfig(seed=3))
    save_checkpoint(m, tmp_path / "ckpt")
    cfg_path = tmp_path / "ckpt" / "adapter_config.json"
    meta = json.loads(cfg_path.read_text())
    assert {"config", "format"} <= set(meta)
    assert {"sha256", "structure_sha256", "norm", "projections", "torch", "transformers"} <= set(meta[FINGERPRINT_KEY])
    bare = backbone_fingerprint(build_backbone("tiny", seed=3)[0])      # the same without LoRA injected
    other = backbone_fingerprint(build_backbone("tiny", seed=4)[0])
    assert {k: meta[FINGERPRINT_KEY][k] for k in bare} == bare
    assert other["sha256"] != bare["sha256"] and other["structure_sha256"] == bare["structure_sha256"]
    # another seed's weights are told apart by far more than the tolerance, by every projection
    gap = np.abs(np.subtract(other["projections"], bare["projections"])) / bare["norm"]
    assert gap.min() > 1e3 * FINGERPRINT_RTOL, gap
    load_checkpoint(tmp_path / "ckpt")
    del meta[FINGERPRINT_KEY]                         # as written before fingerprints
    cfg_path.write_text(json.dumps(meta))
    back = load_checkpoint(tmp_path / "ckpt")
    assert back.config == m.config


def test_a_rebuilt_tiny_backbone_with_other_bytes_but_the_same_weights_is_accepted(tmp_path):
    """Another CPU may round the initialisation's last bit differently: the bytes (sha256) differ,
    the weights do not. Such a backbone is accepted; one whose weights moved beyond rounding is not."""
    import torch

    from adapter.checkpoint import check_backbone_fingerprint, fingerprint_record

    m = AnyviewMeter(AdapterConfig(seed=2))
    data = {"backbone_fingerprint": fingerprint_record(m)}
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in m.backbone.parameters():
            p.mul_(1 + 2e-7 * torch.randn(p.shape, generator=gen))         # about one float32 ulp
    check_backbone_fingerprint(data, m.backbone, config=m.config, source=tmp_path)
    assert fingerprint_record(m)["sha256"] != data["backbone_fingerprint"]["sha256"]
    with torch.no_grad():
        next(iter(m.backbone.parameters())).mul_(1.01)                    # one tensor 1 % off
    with pytest.raises(InputError, match="no longer matches"):
        check_backbone_fingerprint(data, m.backbone, config=m.config, source=tmp_path)


def test_a_checkpoint_whose_rebuilt_tiny_backbone_changed_is_refused(tmp_path):
    import json

    from adapter.checkpoint import FINGERPRINT_KEY

    save_checkpoint(AnyviewMeter(AdapterConfig()), tmp_path / "ckpt")
    cfg_path = tmp_path / "ckpt" / "adapter_config.json"
    meta = json.loads(cfg_path.read_text())
    meta[FINGERPRINT_KEY]["projections"][0] += 1.0  # weights drawn again
    meta[FINGERPRINT_KEY]["sha256"] = "0" * 64        # as if torch or transformers initialised differently
    cfg_path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"ckpt: the builtin tiny backbone rebuilt from seed 0 no longer matches"):
        load_checkpoint(tmp_path / "ckpt")
    meta[FINGERPRINT_KEY] = "abc"
    cfg_path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="backbone_fingerprint must be an object"):
        load_checkpoint(tmp_path / "ckpt")
    assert load_checkpoint(tmp_path / "ckpt", meta=True).config.backbone == "tiny"   # counts need no weights
