"""scripts/pretrain_base.py's clip construction (the recipe's pieces that are not the model)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from pretrain_base import even_frames  # noqa: E402


def test_even_frames_keeps_the_ends_and_spreads_evenly():
    assert even_frames(24, 8).tolist() == [0, 3, 7, 10, 13, 16, 20, 23]
    assert even_frames(8, 8).tolist() == list(range(8))
    assert even_frames(24, 2).tolist() == [0, 23]
    for F, L in [(24, 16), (32, 8), (9, 5)]:
        k = even_frames(F, L)
        assert len(k) == L and k[0] == 0 and k[-1] == F - 1 and np.all(np.diff(k) > 0)
        assert np.diff(k).max() - np.diff(k).min() <= 1        # strides differ by rounding only


@pytest.mark.parametrize("F,L", [(8, 9), (8, 1), (8, 0)])
def test_even_frames_refuses_what_the_execution_cannot_give(F, L):
    with pytest.raises(ValueError, match="normal clip"):
        even_frames(F, L)


def test_a_base_pretrained_with_step_labels_is_read_with_them(tmp_path):
    # save_base records the prompt form; loading the folder gives the labelled byte prompt by default
    from pretrain_base import save_base

    from adapter.backbone import backbone_defaults
    from adapter.model import AdapterConfig, AnyviewMeter
    from adapter.predict import encode_prompt
    from adapter.sequence import PromptIds

    raw = AnyviewMeter(AdapterConfig(use_lora=False, image_size=128))
    save_base(raw, tmp_path / "base", {"prompt": "bytes-labelled"})
    assert backbone_defaults(str(tmp_path / "base")).sequence == "labelled"
    model = AnyviewMeter(AdapterConfig(backbone=str(tmp_path / "base"), image_size=128))
    p = encode_prompt(model, "push the cube")
    assert isinstance(p, PromptIds) and p.per_step and bytes(p.labels[2]) == b"Frame 4: "
    save_base(raw, tmp_path / "plain", {})
    assert backbone_defaults(str(tmp_path / "plain")).sequence == "short"
