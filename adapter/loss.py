"""Progress supervision (the paper's Sec. III-E).

A target y in [0, 1] is split linearly between its two nearest bin centres (soft two-bin
label); targets below the first centre or above the last put all mass on the end bin. The loss
over labeled steps is ``mean_t w_t [CE(q_t, p_t) + 0.5 (y_hat_t - y_t)^2]`` with per-frame
weights from training-bin frequencies; unlabeled clips (progress null, e.g. failures) and
steps marked unlabeled contribute nothing.

Shapes: B clips, T steps, V views, K bins.
"""

from __future__ import annotations

import torch


def soft_targets(y: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """(…,) targets -> (…, K) two-bin soft labels over increasing ``centres``."""
    K = len(centres)
    y = y.clamp(float(centres[0]), float(centres[-1]))
    idx = torch.searchsorted(centres.contiguous(), y.contiguous(), right=True).clamp(1, K - 1)
    lo, hi = centres[idx - 1], centres[idx]
    w_hi = ((y - lo) / (hi - lo)).clamp(0, 1)
    q = torch.zeros(y.shape + (K,), dtype=y.dtype, device=y.device)
    q.scatter_(-1, (idx - 1)[..., None], (1 - w_hi)[..., None])
    q.scatter_add_(-1, idx[..., None], w_hi[..., None])
    return q


def bin_weights(train_targets: torch.Tensor, centres: torch.Tensor, *, max_weight: float = 10.0) -> torch.Tensor:
    """(K,) inverse-frequency weights of the bins, from all labeled training targets, mean 1."""
    counts = soft_targets(train_targets.reshape(-1), centres).sum(0)
    w = counts.sum() / (len(centres) * counts.clamp_min(1e-6))
    w = w.clamp(max=max_weight)
    return w / (w * counts).sum() * counts.sum()


def objective_terms(objective: str, bin_weight: torch.Tensor | None) -> dict:
    """``progress_loss`` keyword weights of a named objective: ``paper`` (CE + 0.5 MSE, bin weights),
    ``mse`` (the squared error of the expected progress alone, unweighted) or ``ce`` (CE + 0.5 MSE
    without the bin weights: on single frames from random weights it read progress 9-18 % better than
    ``mse`` at the same CPU, where ``paper``'s weights of up to 10x had stalled it; bench/RESULTS.md,
    "Why the first tiny-base learned nothing" and session 16)."""
    if objective == "mse":
        return dict(bin_weight=None, ce_weight=0.0, mse_weight=1.0)
    if objective == "ce":
        return dict(bin_weight=None, ce_weight=1.0, mse_weight=0.5)
    if objective != "paper":
        raise ValueError(f"objective must be paper, mse or ce, got {objective!r}")
    return dict(bin_weight=bin_weight, ce_weight=1.0, mse_weight=0.5)


def progress_loss(probs: torch.Tensor, progress: torch.Tensor, target: torch.Tensor, labeled: torch.Tensor,
                  centres: torch.Tensor, *, bin_weight: torch.Tensor | None = None, mse_weight: float = 0.5,
                  ce_weight: float = 1.0, per_view_probs: torch.Tensor | None = None, consistency_weight: float = 0.0) -> torch.Tensor:
    """The progress objective.

    Args:
        probs: (B, T, K) the distribution that forms the prediction (readout).
        progress: (B, T) predicted progress.
        target: (B, T) labels (any value where unlabeled).
        labeled: (B, T) bool; False for unlabeled clips and steps.
        centres: (K,) bin centres.
        bin_weight: (K,) per-bin weights; the frame weight is that of the target's soft label.
        ce_weight: weight of the cross-entropy term (1 in the paper; 0 gives plain regression of the
            expected progress, which the tiny base's pretraining uses).
        per_view_probs: (B, T, V, K) for the optional single-view consistency term.
        consistency_weight: weight of the variance of per-view progress (0 by default, as in the paper).

    Returns:
        scalar loss (0 with grad when nothing is labeled).
    """
    q = soft_targets(target.clamp(0, 1), centres)                              # (B, T, K)
    ce = -(q * probs.clamp_min(1e-12).log()).sum(-1)
    mse = (progress - target) ** 2
    w = torch.ones_like(ce) if bin_weight is None else (q * bin_weight).sum(-1)
    per = w * (ce_weight * ce + mse_weight * mse)
    n = labeled.sum()
    loss = (per * labeled).sum() / n.clamp_min(1) if n > 0 else probs.sum() * 0.0
    if consistency_weight > 0 and per_view_probs is not None:
        pv = per_view_probs @ centres                                            # (B, T, V)
        loss = loss + consistency_weight * pv.var(dim=-1, unbiased=False).mean()
    return loss
