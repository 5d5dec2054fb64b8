import pytest
import torch

from adapter.sequence import additive_mask, attention_allowed, batch_layout

# prompt token 0; frames are [vision start, vision end] (no image tokens here) + a progress token:
# t=0: F00 = 1 2, p00 = 3, F01 = 4 5, p01 = 6;  t=1: F10 = 7 8, p10 = 9, F11 = 10 11, p11 = 12
CAUSAL = ["1" * (i + 1) + "0" * (12 - i) for i in range(13)]
BLOCK = ["1000000000000"] + ["1111111000000"] * 6 + ["1111111111111"] * 6
BLOCK_SELF = ["1000000000000",
              "1110111000000", "1110111000000", "1111111000000",
              "1111110000000", "1111110000000", "1111111000000",
              "1111111110111", "1111111110111", "1111111111111",
              "1111111111110", "1111111111110", "1111111111111"]


def as_matrix(rows):
    return torch.tensor([[c == "1" for c in r] for r in rows])


@pytest.mark.parametrize("mode, rows", [("causal", CAUSAL), ("block", BLOCK), ("block+self-readout", BLOCK_SELF)])
def test_masks_match_hand_written_matrices(mode, rows):
    layout = batch_layout([1], T=2, V=2, tokens_per_image=0)
    assert layout.shape == (1, 13)
    assert layout.progress_pos[0].tolist() == [[3, 6], [9, 12]]
    assert torch.equal(attention_allowed(layout, mode)[0], as_matrix(rows))


def test_padding_keys_are_masked_and_pad_rows_finite():
    layout = batch_layout([1, 3], T=1, V=2, tokens_per_image=1)      # lengths 9 and 11
    allowed = attention_allowed(layout, "block+self-readout")
    assert layout.valid[0].sum() == 9 and layout.valid[1].sum() == 11
    assert not allowed[0, :, 9:][:9].any()                          # real queries never see padding
    for i in (9, 10):
        assert allowed[0, i].tolist() == [j == i for j in range(11)]  # a pad query sees itself only
    mask = additive_mask(layout, "block")
    assert mask.shape == (2, 1, 11, 11) and mask.dtype == torch.float32
    assert torch.all((mask == 0) | (mask == torch.finfo(torch.float32).min))
    soft = torch.softmax(mask, dim=-1)
    assert torch.isfinite(soft).all()


def test_prompt_stays_token_causal_and_future_blocks_masked():
    layout = batch_layout([4], T=3, V=2, tokens_per_image=2)
    for mode in ("block", "block+self-readout"):
        a = attention_allowed(layout, mode)[0]
        kind, step = layout.kind[0], layout.step[0]
        prompt = torch.nonzero(kind == 0).reshape(-1)
        assert torch.equal(a[prompt][:, prompt], torch.tril(torch.ones(4, 4, dtype=torch.bool)))
        assert not a[prompt][:, kind > 0].any()
        later = step[:, None] < step[None, :]
        assert not (a & later).any()                                 # no token sees a future step


def test_unknown_mode():
    with pytest.raises(ValueError, match="attention mode"):
        attention_allowed(batch_layout([1], 1, 1, tokens_per_image=0), "bidirectional")


def test_step_labels_precede_the_first_view_of_each_step_only():
    # the tiny base's labelled byte prompt: one label per time step (before its first view), exact ids
    from adapter.sequence import PromptIds, input_ids

    class Ids:
        vision_start, vision_end, image_pad, progress, pad = 1, 3, 2, 4, 0

    prompt = PromptIds((9,), ((21, 22), (31, 32), (41, 42)), per_step=True)
    ids, layout = input_ids([prompt], 3, 2, tokens_per_image=1, token_ids=Ids)
    F = [1, 2, 3, 4]                                                   # one frame and its progress token
    assert ids[0].tolist() == [9] + F + F + [21, 22] + F + F + [31, 32] + F + F
    # labels are text: token-causal, outside every block, so block attention cannot reach a later label
    assert (layout.kind[0] == 0).sum() == 5
    allowed = attention_allowed(layout, "block")[0]
    label_of_step_2 = 9 + 2                                           # position of id 31
    assert not allowed[:label_of_step_2, label_of_step_2].any()
    # per image (Robometer): every frame after the first has its own label
    per_image = PromptIds((9,), ((21,), (31,), (41,)))
    ids, _ = input_ids([per_image], 2, 2, tokens_per_image=1, token_ids=Ids)
    assert ids[0].tolist() == [9] + F + [21] + F + [31] + F + [41] + F
    with pytest.raises(ValueError, match="labels for 4 time steps"):
        input_ids([prompt], 5, 1, tokens_per_image=1, token_ids=Ids)
