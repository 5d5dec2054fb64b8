"""FlexAttention with a BlockMask inside the model predicts what dense-mask SDPA does."""

from __future__ import annotations

import shutil

import pytest
import torch

from adapter.model import AdapterConfig, AnyviewMeter
from adapter.sequence import attention_allowed, batch_layout, block_mask_from_allowed

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="FlexAttention is compiled by torch.compile, which needs a C compiler")


def test_block_mask_has_the_allowed_pattern():
    layout = batch_layout([3, 5], 2, 2, tokens_per_image=4)
    allowed = attention_allowed(layout, "block+self-readout")
    bm = block_mask_from_allowed(allowed)
    B, L = layout.shape
    assert tuple(bm.shape) == (B, 1, L, L)
    b, q, k = torch.meshgrid(torch.arange(B), torch.arange(L), torch.arange(L), indexing="ij")
    assert torch.equal(bm.mask_mod(b, torch.zeros_like(b), q, k), allowed)     # element-wise the same visibility


def test_flex_model_equals_sdpa_model():
    torch.manual_seed(0)
    kw = dict(geometry="patch+qk", attention="block+self-readout", image_size=64)
    sdpa = AnyviewMeter(AdapterConfig(**kw))
    flex = AnyviewMeter(AdapterConfig(inner_attention="flex_attention", **kw))
    with torch.no_grad():
        for p in sdpa.parameters():
            if p.requires_grad:
                p.add_(0.02 * torch.randn_like(p))
    flex.load_state_dict(sdpa.state_dict())
    sdpa.eval(), flex.eval()
    frames, rays = torch.rand(2, 3, 2, 3, 64, 64), torch.randn(2, 3, 2, 4, 6)
    prompts = [[1, 2, 3, 4], [5, 6]]                                             # padding in the batch
    with torch.no_grad():                                                       # no flex backward on CPU
        a = sdpa(frames, prompts, rays)
        b = flex(frames, prompts, rays)
    torch.testing.assert_close(b["progress"], a["progress"], rtol=0, atol=1e-5)
    torch.testing.assert_close(b["per_view"], a["per_view"], rtol=0, atol=1e-5)
