"""Progress metrics of the paper (pure numpy): MAE, Kendall tau_a, cross-view spread, bootstrap.

- MAE: mean absolute error over the labeled steps of a clip, averaged over clips.
- tau_a: Kendall's tau_a of predictions against labels within a clip, ``(C - D) / (T (T-1) / 2)``
  with C and D the concordant and discordant pairs; a pair tied in either sequence counts as
  neither, so ties pull tau_a toward 0 (normalised by all time-step pairs, as in the paper).
- sigma_view: for one state (episode, step) seen by several cameras, the standard deviation of
  the predictions across cameras (population, ddof 0), averaged over states.
- Upstream metrics, named as their papers name them (``summarize`` reports each on the clips
  where it is defined, NaN where there are none):
  - ``voc``, value-order correlation (GVL: Ma et al. 2024, "Vision Language Models are In-Context
    Value Learners", ICLR 2025): Spearman's rank correlation between the predicted values of a
    clip's frames and their true chronological order (the frame indices), on shuffled clips.
  - ``reward_alignment`` (Robometer, robometer/robometer ``evals/compile_results.py``
    ``run_reward_alignment_eval_per_trajectory``): Pearson correlation of predicted against labelled
    progress per successful trajectory, averaged over them; a trajectory whose correlation is
    undefined (a constant prediction) counts 0, as upstream.
  - ``policy_ranking_kendall`` / ``policy_ranking_spearman`` (Robometer's policy-ranking evaluation): Kendall's tau (tau-b: scipy's
    ``kendalltau``, which Robometer's evaluation utilities call) and Spearman's rho between the final predicted
    progress and the final true progress across the executions of one task, averaged over tasks;
    from normal (forward) clips, the final prediction of an execution averaged over its cameras.
  - ``success_auprc`` (Robometer's ``success_auprc``, sklearn's ``average_precision_score``):
    average precision of the final predicted progress (normal clips, averaged over cameras) as a
    score for ``outcome == "success"``, across executions; needs both outcomes among them.
- Paired trajectory bootstrap: resample episodes (all their clips together) with replacement,
  recompute both methods' metric on the same resample, percentile interval of the difference;
  with several training seeds per method, seeds are resampled too (``paired_bootstrap_seeds``).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np


def clip_mae(pred: np.ndarray, label: np.ndarray) -> float:
    """(T,) predictions and labels -> mean |pred - label|."""
    pred, label = np.asarray(pred, float), np.asarray(label, float)
    return float(np.mean(np.abs(pred - label)))


def tau_a(pred: np.ndarray, label: np.ndarray) -> float:
    """Kendall's tau_a of one clip (all T (T-1) / 2 pairs in the denominator).

    Args:
        pred, label: (T,) with T >= 2.
    """
    x, y = np.asarray(pred, float), np.asarray(label, float)
    T = len(x)
    if T < 2:
        raise ValueError("tau_a needs at least two steps")
    i, j = np.triu_indices(T, k=1)
    s = np.sign(x[j] - x[i]) * np.sign(y[j] - y[i])
    return float(s.sum() / (T * (T - 1) / 2))


def sigma_view(preds_by_view: Sequence[np.ndarray]) -> float:
    """Cross-view spread of one episode: V arrays (T,) of the same steps -> mean over steps of the std."""
    P = np.stack([np.asarray(p, float) for p in preds_by_view])             # (V, T)
    if P.shape[0] < 2:
        return float("nan")
    return float(P.std(axis=0).mean())


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's r of two (n,) sequences; NaN when either is constant or n < 2."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2:
        return float("nan")
    dx, dy = x - x.mean(), y - y.mean()
    den = np.sqrt(np.sum(dx * dx) * np.sum(dy * dy))
    return float(np.sum(dx * dy) / den) if den > 0 else float("nan")


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho of two (n,) sequences: Pearson's r of their ranks (ties: average rank)."""
    from scipy.stats import rankdata

    return pearson(rankdata(np.asarray(x, float)), rankdata(np.asarray(y, float)))


def kendall_tau_b(x: np.ndarray, y: np.ndarray) -> float:
    """Kendall's tau-b of two (n,) sequences (ties corrected; scipy's default); NaN when undefined."""
    from scipy.stats import kendalltau

    if len(x) < 2:
        return float("nan")
    return float(kendalltau(np.asarray(x, float), np.asarray(y, float)).statistic)


def value_order_correlation(pred: np.ndarray, frames: np.ndarray) -> float:
    """GVL's VOC of one clip: Spearman between the (T,) predictions and the (T,) displayed frames'
    true order (their frame indices)."""
    return spearman(pred, frames)


def average_precision(scores: np.ndarray, positive: np.ndarray) -> float:
    """Average precision of (n,) scores for (n,) bool labels, as sklearn's ``average_precision_score``:
    ``sum_k (R_k - R_{k-1}) P_k`` over the distinct score thresholds, highest first; NaN without
    both classes."""
    s, y = np.asarray(scores, float), np.asarray(positive, bool)
    if y.all() or not y.any():
        return float("nan")
    order = np.argsort(-s, kind="stable")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]      # the last index of each distinct score
    tp = np.cumsum(y)[last]
    precision, recall = tp / (last + 1), tp / y.sum()
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def _nan0(x: float) -> float:
    return 0.0 if not np.isfinite(x) else x


def _final_progress(clips: list[dict]) -> list[dict]:
    """One record per execution from its normal clips: mean final prediction over its cameras,
    final label (None unlabeled), outcome and task."""
    by: dict[str, dict] = {}
    for i, c in enumerate(clips):
        if c.get("clip_type", "normal") != "normal":
            continue
        e = by.setdefault(c.get("episode", f"#{i}"), {"pred": [], "label": None, "outcome": c.get("outcome"),
                                         "task": c.get("task", "")})
        e["pred"].append(float(np.asarray(c["pred"], float)[-1]))
        if c.get("label") is not None:
            e["label"] = float(np.asarray(c["label"], float)[-1])
    return [dict(e, pred=float(np.mean(e["pred"]))) for e in by.values()]


def upstream_metrics(clips: list[dict]) -> dict:
    """GVL's and Robometer's metrics of per-clip predictions (module docstring).

    Args:
        clips: dicts with ``pred`` (T,), ``label`` (T,) or None, ``clip_type``, ``frames`` (T,)
            displayed frame indices, ``outcome``, ``episode``, optional ``task``.

    Returns:
        ``{"voc", "reward_alignment", "policy_ranking_kendall", "policy_ranking_spearman",
        "policy_ranking_executions", "success_auprc"}``, numbers only (NaN where the clips hold
        nothing to compute it on; executions: how many the ranking was computed over).
    """
    shuffled = [c for c in clips if c.get("clip_type") == "shuffled" and c.get("frames") is not None]
    voc = float(np.mean([_nan0(value_order_correlation(c["pred"], c["frames"])) for c in shuffled])) \
        if shuffled else float("nan")
    good = [c for c in clips if c.get("label") is not None and c.get("outcome") == "success"]
    align = float(np.mean([_nan0(pearson(c["label"], c["pred"])) for c in good])) if good else float("nan")
    finals = _final_progress(clips)
    kend, spear, n = [], [], 0
    for task in sorted({f["task"] for f in finals}):
        lab = [f for f in finals if f["task"] == task and f["label"] is not None]
        k = kendall_tau_b([f["pred"] for f in lab], [f["label"] for f in lab])
        if np.isfinite(k):
            kend.append(k)
            spear.append(spearman([f["pred"] for f in lab], [f["label"] for f in lab]))
            n += len(lab)
    auprc = average_precision([f["pred"] for f in finals], [f["outcome"] == "success" for f in finals]) \
        if finals else float("nan")
    return {"voc": voc, "reward_alignment": align,
            "policy_ranking_kendall": float(np.mean(kend)) if kend else float("nan"),
            "policy_ranking_spearman": float(np.mean(spear)) if spear else float("nan"),
            "policy_ranking_executions": n, "success_auprc": auprc}


def summarize(clips: list[dict]) -> dict:
    """MAE and tau_a over labeled clips (dicts with ``pred``, ``label``; unlabeled: label None),
    and the upstream metrics (``upstream_metrics``)."""
    lab = [c for c in clips if c.get("label") is not None]
    up = upstream_metrics(clips)
    if not lab:
        return {"mae": float("nan"), "tau_a": float("nan"), "clips": 0, **up}
    return {"mae": float(np.mean([clip_mae(c["pred"], c["label"]) for c in lab])),
            "tau_a": float(np.mean([tau_a(c["pred"], c["label"]) for c in lab])), "clips": len(lab), **up}


def paired_bootstrap(clips_a: list[dict], clips_b: list[dict], *, metric: str = "mae", n_boot: int = 2000,
                     seed: int = 0, level: float = 0.95) -> dict:
    """Paired trajectory bootstrap of ``metric(a) - metric(b)``.

    Clips are matched by episode, clip type and first camera (the battery camera: a joint model's
    (battery, canonical) clip pairs with a one-view model's battery clip and with late fusion's);
    resampling draws episodes with replacement and takes all of an episode's clips from both.

    Returns:
        ``{"diff", "low", "high", "n_episodes"}``: the observed difference and its interval.
    """
    r = paired_bootstrap_seeds([clips_a], [clips_b], metric=metric, n_boot=n_boot, seed=seed, level=level)
    return {k: r[k] for k in ("diff", "low", "high", "n_episodes")}


def clip_key(c: dict) -> tuple:
    """What pairs a clip of one evaluation with the same clip of another: (episode, first view,
    clip type). A one-view model's clip and a joint model's share the first view."""
    return (c["episode"], c["views"][0], c.get("clip_type", "normal"))


def unpaired_label(clips_a: list[dict], clips_b: list[dict]) -> tuple | None:
    """The key of the first paired clip whose labels (or displayed frames) differ between the two
    sides, or None: two evaluations of different data share episode names, not labels."""
    b_by = {clip_key(c): c for c in clips_b if c.get("label") is not None}
    for c in clips_a:
        o = b_by.get(clip_key(c)) if c.get("label") is not None else None
        if o is None:
            continue
        la, lb = np.asarray(c["label"], float), np.asarray(o["label"], float)
        if la.shape != lb.shape or not np.allclose(la, lb, rtol=0, atol=1e-6):
            return clip_key(c)
        if "frames" in c and "frames" in o and list(c["frames"]) != list(o["frames"]):
            return clip_key(c)
    return None


def paired_bootstrap_seeds(runs_a: Sequence[list[dict]], runs_b: Sequence[list[dict]], *, metric: str = "mae",
                           n_boot: int = 2000, seed: int = 0, level: float = 0.95) -> dict:
    """Paired bootstrap over executions and training seeds of ``metric(a) - metric(b)``.

    ``runs_a[r]`` and ``runs_b[r]`` are the per-clip predictions of the two methods trained with
    seed r (paired by position: the same seed draws the same clips). The observed difference is
    the mean over seeds of each seed's difference; each resample draws R seeds and X executions
    with replacement (the same ones for a and b), so the interval carries both the spread over
    test executions and the spread between training runs. With one seed this is the paired
    trajectory bootstrap (``paired_bootstrap``), draw for draw.

    Args:
        runs_a, runs_b: R lists of clip dicts each (R >= 1, the same R).

    Returns:
        ``{"diff", "low", "high", "n_episodes", "n_seeds", "per_seed"}`` (per_seed: R observed
        differences).
    """
    if len(runs_a) != len(runs_b) or not runs_a:
        raise ValueError(f"needs the same number of runs (seeds) on both sides, got {len(runs_a)} and {len(runs_b)}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    key = clip_key
    f: Callable = clip_mae if metric == "mae" else tau_a
    per_run = []
    for clips_a, clips_b in zip(runs_a, runs_b):
        b_by = {key(c): c for c in clips_b if c.get("label") is not None}
        pairs = [(c, b_by[key(c)]) for c in clips_a if c.get("label") is not None and key(c) in b_by]
        if not pairs:
            raise ValueError("no labeled clips in common")
        per_ep: dict = {}
        for a, b in pairs:
            acc = per_ep.setdefault(a["episode"], [0.0, 0.0, 0])
            acc[0] += f(a["pred"], a["label"])
            acc[1] += f(b["pred"], b["label"])
            acc[2] += 1
        per_run.append(per_ep)
    episodes = sorted(set.intersection(*(set(p) for p in per_run)))
    if not episodes:
        raise ValueError("the runs share no labeled episodes")
    sums = np.array([[p[e] for e in episodes] for p in per_run], dtype=np.float64)   # (R, X, 3): runs, executions
    per_seed = (sums[:, :, 0].sum(1) - sums[:, :, 1].sum(1)) / sums[:, :, 2].sum(1)   # (R,)
    n_seeds = len(per_run)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(episodes), size=(n_boot, len(episodes)))              # (n_boot, X)
    if n_seeds == 1:
        s = sums[0][idx].sum(axis=1)                                                 # (n_boot, 3)
        diffs = (s[:, 0] - s[:, 1]) / s[:, 2]
    else:
        sidx = rng.integers(0, n_seeds, size=(n_boot, n_seeds))                      # (n_boot, R)
        s = sums[sidx[:, :, None], idx[:, None, :]].sum(axis=2)                      # (n_boot, R, 3)
        diffs = ((s[..., 0] - s[..., 1]) / s[..., 2]).mean(axis=1)
    lo, hi = np.quantile(diffs, [(1 - level) / 2, 1 - (1 - level) / 2])
    return {"diff": float(per_seed.mean()), "low": float(lo), "high": float(hi), "n_episodes": len(episodes),
            "n_seeds": n_seeds, "per_seed": [float(x) for x in per_seed]}


def auroc(positive: Sequence[float], negative: Sequence[float]) -> float:
    """Area under the ROC curve of scores separating ``positive`` from ``negative`` examples: the
    probability that a random positive scores above a random negative, ties counting one half
    (the Mann-Whitney U statistic over ``len(positive) * len(negative)``); NaN if either is empty."""
    pos = np.asarray(positive, dtype=np.float64)[:, None]
    neg = np.asarray(negative, dtype=np.float64)[None, :]
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    return float(np.mean((pos > neg) + 0.5 * (pos == neg)))


def auroc_standard_error(auc: float, n_positive: int, n_negative: int) -> float:
    """Standard error of an AUROC from ``n_positive`` and ``n_negative`` independent examples
    (Hanley and McNeil 1982, exponential approximation: ``Q1 = A / (2 - A)``, ``Q2 = 2 A^2 / (1 + A)``,
    ``SE^2 = (A (1 - A) + (n_p - 1)(Q1 - A^2) + (n_n - 1)(Q2 - A^2)) / (n_p n_n)``); NaN if either is 0."""
    a, n_p, n_n = float(auc), int(n_positive), int(n_negative)
    if n_p == 0 or n_n == 0 or not np.isfinite(a):
        return float("nan")
    q1, q2 = a / (2 - a), 2 * a * a / (1 + a)
    return float(np.sqrt(max(a * (1 - a) + (n_p - 1) * (q1 - a * a) + (n_n - 1) * (q2 - a * a), 0.0) / (n_p * n_n)))
