"""The token sequence of a clip and its attention masks (the paper's Sec. III-D).

Layout of one clip with T time steps and V views (frames interleaved per time step)::

    prompt ... | [vs img*N ve] p_1^1 [vs img*N ve] p_1^2 | [vs img*N ve] p_2^1 ... |
                 \\___ F_1^1 __/        \\___ F_1^2 __/
                 \\_______________________ B_1 ___________________/

``F_t^v`` is view v's frame at step t (vision start to vision end), ``p_t^v`` its progress token,
``B_t`` the block of step t (first view's vision start through the last view's progress token).
Batches are right-padded.

Robometer's own sequence (``PromptIds``, Qwen's chat template with ``add_vision_id``) puts a text
label before every frame: ``<|im_start|>user\n{prompt}Picture 1: F_1 p_1 Picture 2: F_2 p_2 ...``;
label tokens are text (kind 0) between the progress token of one frame and the next frame. The tiny
base's labelled byte prompt (``labelled``) labels time steps instead: ``{prompt} B_1 Frame 2: B_2 ...``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import torch

AttentionMode = Literal["causal", "block", "block+self-readout"]
ATTENTION_MODES = ("causal", "block", "block+self-readout")


@dataclass(frozen=True, eq=False)
class Layout:
    """Per-token metadata of a padded batch; every tensor is (B, L) unless noted.

    Attributes:
        kind: 0 prompt, 1 vision start, 2 image token, 3 vision end, 4 progress token, -1 padding.
        step: time step t of frame and progress tokens (-1 elsewhere).
        view: view v of frame and progress tokens (-1 elsewhere).
        frame: index t * V + v for the tokens of F_t^v (vision start..vision end), -1 elsewhere.
        readout: index t * V + v for p_t^v, -1 elsewhere.
        progress_pos: (B, T, V) positions of the progress tokens.
        valid: True for real tokens.
    """

    kind: torch.Tensor
    step: torch.Tensor
    view: torch.Tensor
    frame: torch.Tensor
    readout: torch.Tensor
    progress_pos: torch.Tensor
    valid: torch.Tensor

    @property
    def shape(self):
        return self.kind.shape


@dataclass(frozen=True)
class PromptIds:
    """Text token ids of a clip whose frames carry labels.

    Robometer's "Picture k: " labels every image (``per_step`` False: frame f = t * V + v gets
    label f); the tiny base's labelled byte prompt labels every time step (``per_step`` True: the
    first view of step t gets label t, the other views of the step none), so a label says how far
    into the clip a step is whatever the number of views.

    Attributes:
        prompt: every token before the first frame's vision start (the chat turn's opening, the
            prompt and, for Robometer, the first frame's label).
        labels: ``labels[k]`` is the text before image k + 2 (``per_step``: before time step
            k + 2), k = 0, 1, ..., for as many as a clip may hold.
        per_step: labels per time step instead of per image.
    """

    prompt: tuple[int, ...]
    labels: tuple[tuple[int, ...], ...]
    per_step: bool = False

    def label(self, f: int, n_views: int = 1) -> list[int]:
        """The text ids before frame f (t * V + v, 0-based) of a clip with ``n_views`` views."""
        if f == 0:
            return []
        t, v = divmod(f, n_views)
        if self.per_step and v:
            return []
        k = (t if self.per_step else f) - 1
        if k >= len(self.labels):
            unit = "time steps" if self.per_step else "frames"
            raise ValueError(f"the prompt has labels for {len(self.labels) + 1} {unit}, the clip reached "
                             f"{'step' if self.per_step else 'frame'} {k + 2}")
        return list(self.labels[k])

    def text(self, n_frames: int, n_views: int = 1) -> tuple[list[int], list[list[int]]]:
        """(prompt ids, the label ids before frames 1..n-1 (0-based)) of ``n_frames`` = T x V frames."""
        return list(self.prompt), [self.label(f, n_views) for f in range(1, n_frames)]


def prompt_text(prompt, n_frames: int, n_views: int = 1) -> tuple[list[int], list[list[int]]]:
    """(prompt ids, per-frame label ids) of a plain id list (no labels) or a ``PromptIds``."""
    if isinstance(prompt, PromptIds):
        return prompt.text(n_frames, n_views)
    return list(prompt), [[] for _ in range(max(0, n_frames - 1))]


def clip_layout(prompt_len: int, T: int, V: int, *, tokens_per_image: int = 64,
                label_lens: Sequence[int] | None = None) -> dict[str, list[int]]:
    """Token metadata of one clip as lists (see ``Layout``); ``label_lens[f - 1]`` text tokens
    precede frame f (t * V + v) for f >= 1."""
    kind, step, view, frame, readout = [], [], [], [], []
    for _ in range(prompt_len):
        kind.append(0), step.append(-1), view.append(-1), frame.append(-1), readout.append(-1)
    for t in range(T):
        for v in range(V):
            f = t * V + v
            if f and label_lens is not None:
                for _ in range(label_lens[f - 1]):
                    kind.append(0), step.append(-1), view.append(-1), frame.append(-1), readout.append(-1)
            for k in [1] + [2] * tokens_per_image + [3]:
                kind.append(k), step.append(t), view.append(v), frame.append(f), readout.append(-1)
            kind.append(4), step.append(t), view.append(v), frame.append(-1), readout.append(f)
    return {"kind": kind, "step": step, "view": view, "frame": frame, "readout": readout}


def batch_layout(prompt_lens: list[int], T: int, V: int, *, tokens_per_image: int = 64,
                 label_lens: list[Sequence[int]] | None = None) -> Layout:
    """Right-padded layout of a batch of clips (same T and V, prompts of any length, optional
    per-frame labels as in ``clip_layout``)."""
    labels = label_lens if label_lens is not None else [None] * len(prompt_lens)
    clips = [clip_layout(p, T, V, tokens_per_image=tokens_per_image, label_lens=lab)
             for p, lab in zip(prompt_lens, labels)]
    L = max(len(c["kind"]) for c in clips)
    out = {k: torch.full((len(clips), L), -1, dtype=torch.long) for k in ("kind", "step", "view", "frame", "readout")}
    for b, c in enumerate(clips):
        for k, vals in c.items():
            out[k][b, : len(vals)] = torch.tensor(vals)
    valid = out["kind"] >= 0
    prog = torch.stack([torch.nonzero(out["kind"][b] == 4).reshape(T, V) for b in range(len(clips))])
    return Layout(out["kind"], out["step"], out["view"], out["frame"], out["readout"], prog, valid)


def input_ids(prompts: list, T: int, V: int, *, tokens_per_image: int, token_ids) -> tuple[torch.Tensor, Layout]:
    """Token ids (B, L) of a padded batch and its layout.

    Args:
        prompts: B prompts, each a list of ids or a ``PromptIds`` (labels before frames).
        tokens_per_image: N image tokens per frame.
        token_ids: the backbone's ``TokenIds`` (vision start / end, image pad, progress, pad).
    """
    texts = [prompt_text(p, T * V, V) for p in prompts]                                # (prompt, labels)
    layout = batch_layout([len(p) for p, _ in texts], T, V, tokens_per_image=tokens_per_image,
                          label_lens=[[len(x) for x in lab] for _, lab in texts])
    kind = layout.kind
    ids = torch.full(kind.shape, token_ids.pad, dtype=torch.long)
    for b, (p, lab) in enumerate(texts):
        ids[b, kind[b] == 0] = torch.as_tensor(p + [i for x in lab for i in x], dtype=torch.long)
    ids[kind == 1] = token_ids.vision_start
    ids[kind == 2] = token_ids.image_pad
    ids[kind == 3] = token_ids.vision_end
    ids[kind == 4] = token_ids.progress
    return ids, layout


def attention_allowed(layout: Layout, mode: AttentionMode) -> torch.Tensor:
    """Boolean (B, L, L) visibility, query i (rows) to key j (columns).

    The paper's M_ij, first matching case: a frame never reads its own progress token
    (``block+self-readout``); otherwise j <= i, or i and j in the same block B_t (block modes);
    else masked. Padding keys are masked; a padding query sees only itself (no NaN rows).
    """
    if mode not in ATTENTION_MODES:
        raise ValueError(f"attention mode must be one of {', '.join(ATTENTION_MODES)}, got {mode!r}")
    B, L = layout.shape
    i = torch.arange(L)
    allowed = (i[None, :] <= i[:, None]).expand(B, L, L).clone()       # token-causal
    if mode != "causal":
        s = layout.step
        in_block = (layout.kind >= 1)                                     # frame and progress tokens
        same = (s[:, :, None] == s[:, None, :]) & in_block[:, :, None] & in_block[:, None, :]
        allowed |= same
    if mode == "block+self-readout":
        own = (layout.frame[:, :, None] >= 0) & (layout.frame[:, :, None] == layout.readout[:, None, :])
        allowed &= ~own
    allowed &= layout.valid[:, None, :]
    eye = torch.eye(L, dtype=torch.bool)[None].expand(B, L, L)
    return torch.where(layout.valid[:, :, None], allowed, eye)


def additive_mask(layout: Layout, mode: AttentionMode, *, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Float additive mask (B, 1, L, L): 0 where visible, ``finfo(dtype).min`` elsewhere.

    Float, not bool: transformers passes a 4D mask through unchanged, and a bool mask is
    silently wrong under eager attention.
    """
    return additive_from_allowed(attention_allowed(layout, mode), dtype=dtype)


def additive_from_allowed(allowed: torch.Tensor, *, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(B, Lq, Lk) visibility -> (B, 1, Lq, Lk) additive mask (0 visible, finfo.min masked)."""
    mask = torch.zeros(allowed.shape, dtype=dtype)
    mask.masked_fill_(~allowed, torch.finfo(dtype).min)
    return mask[:, None]


def block_mask_from_allowed(allowed: torch.Tensor, *, device: torch.device | str = "cpu"):
    """(B, L, L) visibility -> a FlexAttention ``BlockMask`` (same visibility, shared by all heads).

    Used with ``inner_attention="flex_attention"``: FlexAttention skips fully masked blocks, which
    the dense additive mask cannot. Needs torch.compile (a C compiler); no backward on CPU.
    """
    from torch.nn.attention.flex_attention import create_block_mask

    allowed = allowed.to(device)
    B, Lq, Lk = allowed.shape

    def mask_mod(b, h, q_idx, kv_idx):
        return allowed[b, q_idx, kv_idx]

    return create_block_mask(mask_mod, B, None, Lq, Lk, device=device)

