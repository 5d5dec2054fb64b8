"""Real-robot test clip types in evaluation: labels follow the displayed frames."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from adapter.model import AdapterConfig, AnyviewMeter
from episodes.clips import real_test_order
from episodes.loader import DatasetStore

from experiments.evaluate import EvalSpec, evaluate


def test_clip_types_reorder_labels_and_are_summarised(synth_data):
    torch.manual_seed(0)
    model = AnyviewMeter(AdapterConfig(image_size=64))
    store = DatasetStore(synth_data, image_size=64)
    types = ("normal", "reversed", "frozen", "recovery")
    m = evaluate(model, store, EvalSpec(views=1, split="test", clip_types=types))
    assert set(m["clip_types"]) == set(types)
    assert all(m["clip_types"][t]["clips"] == 3 * 2 for t in types)
    for c in m["per_clip"]:
        base = store.load(c["episode"]).progress
        order = real_test_order(len(base), c["clip_type"])
        np.testing.assert_allclose(c["label"], base[order], rtol=0, atol=0)
        assert len(c["pred"]) == len(order)
    with pytest.raises(ValueError, match="shuffled"):
        evaluate(model, store, EvalSpec(split="test", clip_types=("shuffled",)))
