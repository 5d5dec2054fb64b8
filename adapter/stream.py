"""Causal online scoring: each new time step is scored from the cached prefix (KV cache).

Offline prediction already makes ``progress[t]`` depend only on frames 0..t under every
attention mode (the masks never let a token see a later step), so feeding one step at a time
with the keys and values of earlier steps cached gives the same numbers, at the cost of one
step's tokens per call. A policy's reward loop needs exactly this.

Shapes: V views, N tokens per frame, H x W model input.
"""

from __future__ import annotations

import torch

from rigtools.rays import TOKEN_STRIDE_PX

from .model import AnyviewMeter
from .sequence import PromptIds, additive_from_allowed, attention_allowed, batch_layout


class StreamingScorer:
    """Score a growing clip step by step.

    Args:
        model: an AnyviewMeter (eval mode recommended).
        prompt_ids: the task prompt's token ids, or a ``PromptIds`` (text labels before frames, per image
            as Robometer's or per time step as the labelled byte prompt, each fed with its frame).
        n_views: views per step (fixed for the stream).
        image_size: (H, W) of the frames given to ``step``.
    """

    def __init__(self, model: AnyviewMeter, prompt_ids: list[int] | PromptIds, *, n_views: int,
                 image_size=(256, 256)):
        from transformers import DynamicCache

        self.model = model
        if isinstance(prompt_ids, PromptIds):
            self.prompt, self.labels = list(prompt_ids.prompt), prompt_ids
        else:
            self.prompt, self.labels = list(prompt_ids), None
        self.V = n_views
        self.H, self.W = image_size
        self.N = (self.H // TOKEN_STRIDE_PX) * (self.W // TOKEN_STRIDE_PX)
        self.t = 0
        bb = model.backbone
        self.cache = DynamicCache(config=bb.config.text_config)
        self.ids = torch.tensor([self.prompt], dtype=torch.long)
        self.key_rays = torch.zeros(1, len(self.prompt), 6)
        self.key_has = torch.zeros(1, len(self.prompt))
        self._run(self.ids, torch.zeros(0, 3, self.H, self.W), None, first=True)

    def _label(self, f: int) -> list[int]:
        """The text before frame f (t * V + v): none for the first frame or a plain prompt."""
        return [] if self.labels is None else self.labels.label(f, self.V)

    def _layout(self, T: int):
        label_lens = None if self.labels is None else [[len(self._label(f)) for f in range(1, T * self.V)]]
        return batch_layout([len(self.prompt)], T, self.V, tokens_per_image=self.N, label_lens=label_lens)

    def _run(self, new_ids, frames, rays, *, first=False):
        model, bb = self.model, self.model.backbone
        T = self.t + (0 if first else 1)
        layout = self._layout(T)
        kind = layout.kind
        total = kind.shape[1]
        start = total - new_ids.shape[1]
        mm_types = (kind == 2).to(torch.int32)
        n_img = T * self.V
        grid = model.image_grid(n_img, self.H, self.W) if n_img else None
        pos, _ = bb.get_rope_index(self.ids, mm_types, image_grid_thw=grid, attention_mask=torch.ones_like(self.ids))
        pos = pos[:, :, start:]
        mask = additive_from_allowed(attention_allowed(layout, model.config.attention)[:, start:, :], dtype=bb.dtype)
        kwargs = {}
        if not first:
            new_grid = model.image_grid(self.V, self.H, self.W)
            vis = model.visual_features(model._pixels(frames).to(bb.dtype), new_grid, rays)
            kwargs.update(mm_encoder_outputs={"image": vis}, image_grid_thw=new_grid)
            if model.qk is not None:
                has = (kind[:, start:] == 2)
                r = torch.zeros(1, new_ids.shape[1], 6)
                r[has] = rays.reshape(-1, 6).float()
                self.key_rays = torch.cat([self.key_rays, r], dim=1)
                self.key_has = torch.cat([self.key_has, has.float()], dim=1)
                kwargs.update(qk_adapters=model.qk, q_rays=r, q_has=has.float(), k_rays=self.key_rays,
                              k_has=self.key_has)
        out = bb(input_ids=new_ids, attention_mask=mask, position_ids=pos, mm_token_type_ids=mm_types[:, start:],
                 cache=self.cache, use_cache=True, **kwargs)
        return out.last_hidden_state, layout, start

    @torch.no_grad()
    def step(self, frames: torch.Tensor, rays: torch.Tensor | None = None) -> dict:
        """Add one time step.

        Args:
            frames: (V, 3, H, W) in [0, 1].
            rays: (V, N, 6) when the model uses geometry.

        Returns:
            ``progress`` (float, the readout) and ``per_view`` (V,) for this step.
        """
        model = self.model
        if (model.ray_encoder is not None or model.qk is not None) and rays is None:
            raise ValueError("this model needs rays for every step")
        ids = self.model.token_ids
        block = []
        for v in range(self.V):
            block += self._label(self.t * self.V + v) + [ids.vision_start] + [ids.image_pad] * self.N + [ids.vision_end, ids.progress]
        new = torch.tensor([block], dtype=torch.long)
        self.ids = torch.cat([self.ids, new], dim=1)
        hidden, layout, start = self._run(new, frames, rays)
        self.t += 1
        pos = layout.progress_pos[0, -1] - start                                      # (V,)
        logits = model.head(hidden[0, pos].float())                                    # (V, K)
        probs = logits.softmax(-1)
        centres = model.centres
        readout = probs[-1] if model.config.readout == "last" else probs.mean(0)
        return {"progress": float(readout @ centres), "per_view": (probs @ centres).tolist()}
