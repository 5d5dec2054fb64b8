"""Clips, splits and the real-robot augmentations (pure functions of indices and labels).

A clip is a list of frame indices into an episode plus the labels that follow the displayed
frames. Everything here is deterministic given a ``numpy.random.Generator``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from rigtools.errors import InputError

Split = Literal["train", "val", "test"]
SPLITS: tuple[Split, ...] = ("train", "val", "test")
ClipType = Literal["normal", "reversed", "frozen", "recovery", "shuffled"]
CLIP_TYPES: tuple[ClipType, ...] = ("normal", "reversed", "frozen", "recovery", "shuffled")
# evaluation's default clips: the forward one and every kind on which frame position alone is no help
TEST_MIX: tuple[ClipType, ...] = CLIP_TYPES


def uniform_indices(n: int, k: int) -> np.ndarray:
    """``k`` frame indices spread uniformly over ``0..n-1`` (first and last included; repeats if n < k).

    Returns:
        (k,) int64.
    """
    if n <= 0 or k <= 0:
        raise ValueError(f"need n > 0 and k > 0, got n={n}, k={k}")
    return np.round(np.linspace(0, n - 1, k)).astype(np.int64)


def _unit_hash(key: str, seed: int) -> float:
    h = hashlib.sha256(f"{seed}:{key}".encode()).digest()
    return int.from_bytes(h[:8], "big") / 2.0**64


def split_of(execution: str, *, fractions: Sequence[float] = (0.7, 0.1, 0.2), seed: int = 0) -> Split:
    """The split of one physical execution, a pure function of its id.

    Every view and every rendering of one execution (say the training rig and the test battery)
    lands in the same split, so no split ever shares an execution.
    """
    f = np.asarray(fractions, dtype=np.float64)
    if f.shape != (3,) or np.any(f < 0) or abs(f.sum() - 1) > 1e-6:
        raise ValueError(f"split fractions must be three numbers >= 0 summing to 1, got {list(fractions)}")
    x = _unit_hash(execution, seed)
    return SPLITS[int(np.searchsorted(np.cumsum(f), x, side="right").clip(0, 2))]


def assign_counts(n: int, fractions: Sequence[float]) -> list[int]:
    """Integer counts summing to ``n`` in the given proportions (largest remainders)."""
    f = np.asarray(fractions, dtype=np.float64)
    raw = n * f / f.sum()
    counts = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - counts))[: n - counts.sum()]:
        counts[i] += 1
    return counts.tolist()


def stratified_splits(kinds: Sequence[str], *, fractions: Sequence[float] = (0.7, 0.1, 0.2),
                      rng: np.random.Generator) -> list[Split]:
    """Split executions so that each split holds every kind in the same proportions.

    Args:
        kinds: (n,) the kind of each execution (success / recovery / failure).

    Returns:
        (n,) split names, one per execution.
    """
    kinds = list(kinds)
    out: list[Split] = ["train"] * len(kinds)
    for kind in sorted(set(kinds)):
        idx = [i for i, k in enumerate(kinds) if k == kind]
        idx = [idx[j] for j in rng.permutation(len(idx))]
        counts = assign_counts(len(idx), fractions)
        pos = 0
        for split, c in zip(SPLITS, counts):
            for i in idx[pos:pos + c]:
                out[i] = split
            pos += c
    return out


# ---- real-robot labels and clips ----------------------------------------------------------------

def check_full_at(full_at: float) -> float:
    """``full_at`` when it is a fraction in (0, 1]: 0 would divide by zero (NaN labels), more than
    1 never reaches 1, a negative value runs backwards."""
    try:
        value = float(full_at)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= 1):
        raise InputError(f"must be a fraction of the episode in (0, 1], got {full_at}", key="--full-at")
    return value


def time_linear_progress(n: int, *, full_at: float = 0.95) -> np.ndarray:
    """Real-robot labels: linear in time, reaching 1 at ``full_at`` of the episode, 1 after.

    Returns:
        (n,) float64 in [0, 1].
    """
    full_at = check_full_at(full_at)
    if n == 1:
        return np.ones(1)
    t = np.arange(n) / (n - 1)
    return np.clip(t / full_at, 0.0, 1.0)


@dataclass(frozen=True)
class AugmentConfig:
    """The paper's real-robot training augmentations (probabilities and ranges as fractions)."""

    p_reverse: float = 0.5
    p_freeze: float = 0.2
    freeze_from: tuple[float, float] = (0.6, 0.9)
    p_step_back: float = 0.2
    step_back_at: tuple[float, float] = (0.4, 0.8)
    step_back_frames: tuple[int, int] = (4, 10)
    p_shuffle: float = 0.0   # not the paper's: a random frame order (base pretraining, where the clock must not help)


def augmented_order(n: int, *, rng: np.random.Generator, config: AugmentConfig = AugmentConfig()) -> tuple[np.ndarray, dict]:
    """A displayed-frame order over an ``n``-frame episode with the training augmentations.

    In order: step back (p=0.2: at a point in 40-80 % of the episode go back 4-10 frames and play
    on), freeze (p=0.2: from a point in 60-90 % repeat that frame), reverse (p=0.5), and, only when
    ``config.p_shuffle`` > 0, a random permutation of the result. Labels follow the displayed frame:
    ``labels[order]``.

    Returns:
        order: (n,) int64 frame indices (length kept); applied: which augmentations fired.
    """
    order = np.arange(n)
    applied = {}
    if rng.random() < config.p_step_back:
        at = int(rng.uniform(*config.step_back_at) * (n - 1))
        back = int(rng.integers(config.step_back_frames[0], config.step_back_frames[1] + 1))
        to = max(at - back, 0)
        order = np.concatenate([np.arange(at + 1), np.arange(to, n)])[:n]
        applied["step_back"] = {"at": at, "to": to}
    if rng.random() < config.p_freeze:
        at = int(rng.uniform(*config.freeze_from) * (n - 1))
        order = order.copy()
        order[at:] = order[at]
        applied["freeze_from"] = at
    if rng.random() < config.p_reverse:
        order = order[::-1].copy()
        applied["reversed"] = True
    # Drawn only when enabled, so the paper's augmentations consume the same random numbers as before.
    if config.p_shuffle > 0 and rng.random() < config.p_shuffle:
        order = rng.permutation(order)
        applied["shuffled"] = True
    return order, applied


def draw_frames(order: np.ndarray, k: int, *, rng: np.random.Generator) -> np.ndarray:
    """``k`` positions of a displayed order, sorted (the paper draws four frames per camera).

    Returns:
        (k,) int64 frame indices into the episode, in display order.
    """
    n = len(order)
    pos = np.sort(rng.choice(n, size=min(k, n), replace=False))
    return order[pos]


def shuffle_seed(key: str) -> int:
    """The seed of an episode's ``shuffled`` clip: a pure function of its name (every view, every
    method and every evaluation of that episode shows the same shuffled order)."""
    return int.from_bytes(hashlib.sha256(f"shuffled:{key}".encode()).digest()[:8], "big")


def real_test_order(n: int, clip_type: ClipType, *, seed: int = 0) -> np.ndarray:
    """The real-robot test clips: ``normal``; ``reversed``; ``frozen`` from 75 %; ``recovery``
    (at 60 % go six frames back and play on to the end); ``shuffled`` (GVL's shuffled frame order:
    a random permutation drawn from ``seed``, never the identity when n >= 2).

    Returns:
        (n,) or, for ``recovery``, frame indices ``0..at`` then ``at-6..n-1`` ((n + 7,) once
        at >= 6: frames at-6..at are shown twice).
    """
    base = np.arange(n)
    if clip_type == "normal":
        return base
    if clip_type == "reversed":
        return base[::-1].copy()
    if clip_type == "frozen":
        at = int(round(0.75 * (n - 1)))
        out = base.copy()
        out[at:] = at
        return out
    if clip_type == "recovery":
        at = int(round(0.6 * (n - 1)))
        to = max(at - 6, 0)
        return np.concatenate([np.arange(at + 1), np.arange(to, n)])
    if clip_type == "shuffled":
        rng = np.random.default_rng(seed)
        out = rng.permutation(n)
        while n >= 2 and np.array_equal(out, base):
            out = rng.permutation(n)
        return out
    raise ValueError(f"unknown clip type '{clip_type}' (known: {', '.join(CLIP_TYPES)})")
