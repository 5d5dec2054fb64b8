"""Ray conditioning: a patch ray encoder on merged visual tokens and Q/K ray adapters.

- ``RayEncoder``: ``x_i' = x_i + g(r_i)``, an MLP whose output layer starts at zero, so the
  pretrained visual features are unchanged at initialisation (ControlNet's zero init).
- ``QKRayAdapter``: after RoPE, ``q_i' = q_i + alpha a_i``, ``k_j' = k_j + alpha b_j`` with
  ``a_i = P (d_i, mu_i)`` and ``b_j = P (mu_j, d_j)`` (direction and moment swapped on the key
  side), ``mu = gate(log(|m| + eps)) * m``. ``P`` starts with orthonormal columns scaled by
  ``c`` and the gate at 1, so the ray-only term ``a_i . b_j = c^2 (d_i . m_j + m_i . d_j)`` is
  proportional to the reciprocal product; ``alpha`` starts at 0, so attention is unchanged.
  Tokens without a ray (text, vision start/end, progress) get zero features.

Shapes: B batch, L tokens, H query heads, G key/value heads, E head dim, D hidden.
"""

from __future__ import annotations

import math

import torch
from torch import nn

EPS_M = 1e-3
ATTENTION_NAME = "anyview_qk"


class RayEncoder(nn.Module):
    """(…, 6) rays -> (…, D) feature offsets; zero at initialisation.

    ``scale`` multiplies the MLP's output (a constant, not a parameter): below 1 the offsets grow
    more slowly relative to the visual features they are added to.
    """

    def __init__(self, d_model: int, hidden: int = 256, *, scale: float = 1.0):
        super().__init__()
        self.scale = float(scale)
        self.net = nn.Sequential(nn.Linear(6, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(),
                                 nn.Linear(hidden, d_model))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, rays: torch.Tensor) -> torch.Tensor:
        return self.scale * self.net(rays)   # x 1.0 is exact: unscaled models are unchanged


def _orthonormal(rows: int, cols: int, generator: torch.Generator) -> torch.Tensor:
    q, _ = torch.linalg.qr(torch.randn(rows, cols, generator=generator, dtype=torch.float64))
    return q[:, :cols].float()   # (rows, cols), orthonormal columns


class QKRayAdapter(nn.Module):
    """Ray offsets for one decoder layer's post-RoPE queries and keys."""

    def __init__(self, n_heads: int, n_kv_heads: int, head_dim: int, *, seed: int = 0, scale: float | None = None):
        super().__init__()
        if head_dim < 6:
            raise ValueError("head_dim must be at least 6")
        g = torch.Generator().manual_seed(seed)
        c = scale if scale is not None else 1.0 / math.sqrt(head_dim)
        P = _orthonormal(head_dim, 6, g) * c                     # (E, 6): P^T P = c^2 I
        self.proj_q = nn.Parameter(P.repeat(n_heads, 1, 1))       # (H, E, 6)
        self.proj_k = nn.Parameter(P.repeat(n_kv_heads, 1, 1))    # (G, E, 6)
        self.gate_w = nn.Parameter(torch.zeros(1))
        self.gate_b = nn.Parameter(torch.zeros(1))
        self.alpha = nn.Parameter(torch.zeros(1))

    def features(self, rays: torch.Tensor, has_ray: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Query-side (d, mu) and key-side (mu, d) features, (B, L, 6) each."""
        d, m = rays[..., :3], rays[..., 3:]
        gate = 2.0 * torch.sigmoid(self.gate_w * torch.log(m.norm(dim=-1, keepdim=True) + EPS_M) + self.gate_b)
        mu = gate * m
        fq = torch.cat([d, mu], dim=-1) * has_ray[..., None]
        fk = torch.cat([mu, d], dim=-1) * has_ray[..., None]
        return fq, fk

    def forward(self, q: torch.Tensor, k: torch.Tensor, q_rays, q_has, k_rays, k_has):
        """q (B, H, Lq, E), k (B, G, Lk, E) -> offset q and k."""
        fq, _ = self.features(q_rays, q_has)
        _, fk = self.features(k_rays, k_has)
        a = torch.einsum("hef,blf->bhle", self.proj_q.to(q.dtype), fq.to(q.dtype))
        b = torch.einsum("gef,blf->bgle", self.proj_k.to(k.dtype), fk.to(k.dtype))
        alpha = self.alpha.to(q.dtype)
        return q + alpha * a, k + alpha * b


def register_attention(inner: str = "sdpa") -> str:
    """Register the attention function that applies Q/K ray adapters, then ``inner`` attention.

    The adapters and rays arrive as forward kwargs (``qk_adapters``: {layer index: adapter},
    ``q_rays``/``q_has``/``k_rays``/``k_has``); layers without an adapter are untouched.
    """
    from transformers import AttentionInterface
    from transformers.modeling_utils import ALL_ATTENTION_FUNCTIONS

    base = ALL_ATTENTION_FUNCTIONS[inner] if inner != "eager" else None

    def attention(module, query, key, value, attention_mask, scaling, dropout=0.0, **kwargs):
        adapters = kwargs.pop("qk_adapters", None)
        q_rays, q_has = kwargs.pop("q_rays", None), kwargs.pop("q_has", None)
        k_rays, k_has = kwargs.pop("k_rays", None), kwargs.pop("k_has", None)
        idx = str(getattr(module, "layer_idx", -1))
        if adapters is not None and idx in adapters and q_rays is not None:
            query, key = adapters[idx](query, key, q_rays, q_has, k_rays, k_has)
        if base is None:
            from transformers.models.qwen3_vl.modeling_qwen3_vl import eager_attention_forward
            return eager_attention_forward(module, query, key, value, attention_mask, scaling=scaling,
                                           dropout=dropout, **kwargs)
        return base(module, query, key, value, attention_mask, scaling=scaling, dropout=dropout, **kwargs)

    name = f"{ATTENTION_NAME}_{inner}"
    AttentionInterface.register(name, attention)
    return name
