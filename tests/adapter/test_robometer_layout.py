"""Local checkpoint folders in Robometer's layouts load their backbone and progress head.

Robometer's RBM stores the Qwen3VLModel as ``self.model`` (keys ``model.language_model.*``,
``model.visual.*``) and its head as ``progress_head.{0,1,4}.*``; LeRobot's port wraps a
Qwen3VLForConditionalGeneration (``model.model.*``) and keeps the Qwen3-VL config under
``vlm_config`` of its own config.json. Built here from the tiny config (no weights downloaded).
"""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import save_file

from adapter.backbone import backbone_prefix, build_backbone, tiny_config
from adapter.model import AdapterConfig, AnyviewMeter, ProgressHead
from rigtools.errors import InputError


def _write(folder, prefix: str, *, lerobot_config: bool, with_head: bool = True):
    folder.mkdir()
    torch.manual_seed(3)
    backbone, _ = build_backbone("tiny", seed=3)
    state = {prefix + k: v.contiguous() for k, v in backbone.state_dict().items()}
    head = ProgressHead(backbone.config.text_config.hidden_size)
    if with_head:
        state.update({f"progress_head.{k.split('.', 1)[1]}": v.contiguous() for k, v in head.state_dict().items()})
        state["frame_pool_attn.weight"] = torch.zeros(1, backbone.config.text_config.hidden_size)
    save_file(state, str(folder / "model.safetensors"))
    cfg = tiny_config().to_dict()
    (folder / "config.json").write_text(json.dumps({"type": "robometer", "vlm_config": cfg} if lerobot_config else cfg))
    return backbone, head


@pytest.mark.parametrize("prefix,lerobot", [("model.", False), ("model.model.", True), ("", False)])
def test_backbone_and_head_load_from_each_layout(tmp_path, prefix, lerobot):
    backbone, head = _write(tmp_path / "ckpt", prefix, lerobot_config=lerobot)
    model = AnyviewMeter(AdapterConfig(backbone=str(tmp_path / "ckpt"), image_size=64))
    loaded = {k: v for k, v in model.backbone.state_dict().items() if "lora_" not in k}
    for k, v in backbone.state_dict().items():
        k2 = k.replace(".weight", ".base_layer.weight") if k + "" not in loaded else k
        assert torch.equal(loaded.get(k, loaded.get(k2)), v), k
    for k, v in head.state_dict().items():
        assert torch.equal(model.head.state_dict()[k], v), k


def test_prefix_detection():
    assert backbone_prefix(["language_model.layers.0.x", "visual.blocks.0.y"]) == ""
    assert backbone_prefix(["model.language_model.a", "model.visual.b", "progress_head.0.weight"]) == "model."
    assert backbone_prefix(["model.model.language_model.a", "model.lm_head.weight"]) == "model.model."
    with pytest.raises(ValueError):
        backbone_prefix(["progress_head.0.weight"])


def test_missing_backbone_tensor_is_named(tmp_path):
    _write(tmp_path / "ckpt", "model.", lerobot_config=False)
    from safetensors.torch import load_file
    state = load_file(str(tmp_path / "ckpt" / "model.safetensors"))
    gone = next(k for k in state if k.startswith("model.language_model.layers.0"))
    del state[gone]
    save_file(state, str(tmp_path / "ckpt" / "model.safetensors"))
    with pytest.raises(InputError, match="lack 1 tensors"):
        AnyviewMeter(AdapterConfig(backbone=str(tmp_path / "ckpt"), image_size=64))
