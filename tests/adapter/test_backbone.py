import torch

from adapter.backbone import build_backbone
from adapter.model import AdapterConfig, AnyviewMeter


def test_local_checkpoint_folder_loads_offline(tmp_path):
    """A Hugging Face folder (config.json + safetensors) loads without any download and gives
    the same backbone weights."""
    model, ids = build_backbone("tiny", seed=3)
    model.save_pretrained(tmp_path / "qwen_tiny")
    back, back_ids = build_backbone(str(tmp_path / "qwen_tiny"))
    sd, bd = model.state_dict(), back.state_dict()
    assert sd.keys() == bd.keys() and all(torch.equal(sd[k], bd[k]) for k in sd)
    assert (back_ids.vision_start, back_ids.image_pad) == (ids.vision_start, ids.image_pad)
    m = AnyviewMeter(AdapterConfig(backbone=str(tmp_path / "qwen_tiny"), use_lora=False))
    assert m.parameter_counts()["lora"] == 0
