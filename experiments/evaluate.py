"""Evaluation the way the paper does it: per-clip predictions, MAE, tau_a, sigma_view, per group.

A test clip is one episode seen by one camera (single-view models), by a battery camera paired
with the canonical camera (joint models), or by that pair with a single-view model's predictions
averaged (late fusion, the paper's "2 views, avg."). Metrics are computed over labeled clips;
sigma_view is the spread, over the cameras of one episode, of predictions for the same step.
"""

from __future__ import annotations

import csv
import html
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import torch

from episodes.loader import Clip, DatasetStore, make_clip

from .baselines import Baselines
from .metrics import sigma_view, summarize

UPSTREAM_KEYS = ("voc", "reward_alignment", "policy_ranking_kendall", "policy_ranking_spearman",
                 "policy_ranking_executions", "success_auprc")

Fusion = Literal["none", "late"]


@dataclass(frozen=True)
class EvalSpec:
    """How clips are formed.

    Attributes:
        views: 1 or 2 cameras per clip.
        pair_with: group of the second camera of a two-view clip (the canonical camera).
        fusion: ``late`` averages a one-view model over the clip's two cameras.
        split: dataset split evaluated.
        exclude_groups: camera groups left out (e.g. the changed-FOV group during model selection).
        max_clips: stop after this many clips (0: all).
        max_episodes: only the split's first episodes in manifest order (0: all); every method
            evaluated with the same value sees the same executions (kinds are shuffled over indices,
            so a prefix is a random subset).
        clip_types: the real-robot test clips to form from each episode (``normal``, ``reversed``,
            ``frozen`` from 75 %, ``recovery`` six frames back at 60 %, ``shuffled`` frame order;
            labels follow the frames). ``episodes.clips.TEST_MIX`` is ``anyview eval``'s default.
    """

    views: int = 1
    pair_with: str | None = "canonical"
    fusion: Fusion = "none"
    split: str = "test"
    exclude_groups: tuple[str, ...] = ()
    max_clips: int = 0
    max_episodes: int = 0
    clip_types: tuple[str, ...] = ("normal",)


def clip_views(groups: dict[str, str], spec: EvalSpec) -> list[list[str]]:
    """The camera tuples of one episode's clips (battery camera first, the paired camera last)."""
    views = list(groups)
    pair = [v for v in views if groups[v] == spec.pair_with] if spec.pair_with else []
    battery = [v for v in views if v not in pair and groups[v] not in spec.exclude_groups]
    if spec.views == 1 and spec.fusion == "none":
        own = [v for v in pair if groups[v] not in spec.exclude_groups]
        return [[v] for v in battery + own]
    if pair:
        return [[v, pair[0]] for v in battery]
    return [[a, b] for a, b in zip(battery[::2], battery[1::2])]


def clip_group(groups: dict[str, str], views: Sequence[str], spec: EvalSpec) -> str:
    """A clip's camera group: its battery camera's group; two cameras without a paired camera: both."""
    if len(views) == 2 and groups[views[1]] != spec.pair_with:
        return f"{groups[views[0]]}+{groups[views[1]]}"
    return groups[views[0]]


@torch.no_grad()
def predict_clip(model, clip: Clip, prompt_ids: list[int], *, fusion: Fusion = "none", source=None) -> dict:
    """Offline (causal) progress of one clip: ``{"pred": (T,), "per_view": (T, V)}``; ``source``
    (the episode) is named if the progress is not finite."""
    from adapter.predict import check_finite_progress

    frames = torch.from_numpy(clip.frames)[None]                       # (1, T, V, 3, S, S)
    rays = torch.from_numpy(clip.rays)[None]                           # (1, T, V, N, 6)
    dev = next(model.parameters()).device
    frames, rays = frames.to(dev), rays.to(dev)
    if fusion == "late":
        per = []
        for v in range(frames.shape[2]):
            out = model(frames[:, :, v:v + 1], [prompt_ids], rays[:, :, v:v + 1])
            check_finite_progress(out["progress"], source=source)
            per.append(out["progress"][0].float().cpu().numpy())
        per_view = np.stack(per, axis=1)
        return {"pred": per_view.mean(axis=1), "per_view": per_view}
    out = model(frames, [prompt_ids], rays)
    check_finite_progress(out["progress"], source=source)
    return {"pred": out["progress"][0].float().cpu().numpy(), "per_view": out["per_view"][0].float().cpu().numpy()}


def evaluate(model, store: DatasetStore, spec: EvalSpec, *, progress: bool = False,
             baselines: Baselines | None = None) -> dict:
    """Predict every clip of a split and summarise.

    Args:
        baselines: fitted image-free baselines (``experiments.baselines``), scored on the same
            clips (``with_baselines``); None: none.

    Returns:
        ``{"mae", "tau_a", "sigma_view", "clips", "groups": {g: {...}}, "clip_types": {t: {...}},
        "per_clip": [...]}`` (``summarize_clips``) where per_clip entries hold episode, views, group,
        clip_type, frames (the displayed frame indices), label (or None), pred, outcome and task;
        with ``baselines`` also ``"baselines": {name: the same summary}`` and ``"baseline_fit"``.
    """
    from tqdm import tqdm

    from adapter.predict import encode_prompt
    from episodes.clips import CLIP_TYPES, real_test_order, shuffle_seed

    unknown = [t for t in spec.clip_types if t not in CLIP_TYPES]
    if unknown:
        raise ValueError(f"unknown clip type(s) {', '.join(unknown)} (known: {', '.join(CLIP_TYPES)})")
    from . import vision_cache

    vision_cache.attach(model)  # the frozen tower's output per image: computed once, reused by every evaluation
    model.eval()
    prompts: dict[str, list[int]] = {}
    per_clip = []
    entries = store.split(spec.split)
    if spec.max_episodes:
        entries = entries[:spec.max_episodes]
    bar = tqdm(entries, desc=f"eval {spec.split}", unit="ep", disable=not progress)
    for entry in bar:
        data = store.load(entry.name)
        if data.task not in prompts:
            prompts[data.task] = encode_prompt(model, data.task)
        for views in clip_views(data.groups, spec):
            for clip_type in spec.clip_types:
                order = real_test_order(len(data.progress), clip_type, seed=shuffle_seed(data.name))
                clip = make_clip(data, views=views, order=order)
                out = predict_clip(model, clip, prompts[data.task], fusion=spec.fusion,
                                   source=entry.path)
                per_clip.append({"episode": data.name, "views": list(views), "group": clip_group(data.groups, views, spec),
                                 "clip_type": clip_type, "frames": order.tolist(),
                                 "label": clip.progress.tolist() if clip.labeled else None,
                                 "pred": out["pred"].tolist(), "outcome": data.outcome, "task": data.task})
            if spec.max_clips and len(per_clip) >= spec.max_clips:
                break
        if spec.max_clips and len(per_clip) >= spec.max_clips:
            break
    out = summarize_clips(per_clip)
    return out if baselines is None else with_baselines(out, baselines)


def with_baselines(metrics: dict, baselines: Baselines) -> dict:
    """``metrics`` (``summarize_clips``) plus ``baselines``: each baseline scored on exactly its
    clips (``summarize_clips`` of ``baseline_clips``, per_clip included, so ``compare`` can pair a
    model with a baseline) and ``baseline_fit`` (what was fitted)."""
    from .baselines import BASELINES, baseline_clips

    out = dict(metrics)
    out["baselines"] = {name: summarize_clips(baseline_clips(metrics["per_clip"], baselines, name))
                        for name in BASELINES}
    out["baseline_fit"] = baselines.describe()
    return out


def summarize_clips(per_clip: list[dict]) -> dict:
    """Overall, per-group and per-clip-type metrics of per-clip predictions (CONTRACT.md ``eval``
    output): MAE, tau_a, sigma_view and the upstream metrics (``metrics.upstream_metrics``)."""
    for c in per_clip:
        c["pred"] = np.asarray(c["pred"], float)
        c["label"] = None if c["label"] is None else np.asarray(c["label"], float)
    overall = summarize(per_clip)
    groups = {}
    for g in sorted({c["group"] for c in per_clip}):
        groups[g] = summarize([c for c in per_clip if c["group"] == g])
    types = sorted({c.get("clip_type", "normal") for c in per_clip})
    clip_types = {t: summarize([c for c in per_clip if c.get("clip_type", "normal") == t]) for t in types}
    # cross-view spread: clips of one episode (same clip type) whose first camera differs, same steps
    by_ep: dict[tuple, list[np.ndarray]] = {}
    for c in per_clip:
        by_ep.setdefault((c["episode"], c.get("clip_type", "normal")), []).append(c["pred"])
    spreads = [sigma_view(p) for p in by_ep.values() if len(p) >= 2 and len({len(x) for x in p}) == 1]
    out = {"mae": overall["mae"], "tau_a": overall["tau_a"],
           "sigma_view": float(np.mean(spreads)) if spreads else float("nan"), "clips": overall["clips"],
           **{k: overall[k] for k in UPSTREAM_KEYS},
           "groups": groups, "clip_types": clip_types,
           "per_clip": [dict(c, pred=c["pred"].tolist(), label=None if c["label"] is None else c["label"].tolist())
                        for c in per_clip]}
    return out


def _num(v, digits: int = 4) -> str:
    return "" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


GROUP_ORDER = ("seen-azimuth", "edge-azimuth", "far-azimuth", "changed-fov")


def results_table(rows: Sequence[tuple[str, dict]], *, fmt: Literal["md", "csv", "html"] = "md",
                  by: Literal["groups", "clip_types"] = "groups") -> str:
    """A table shaped like the paper's Table I: one row per method, MAE / tau_a per camera group
    (``by="groups"``) or per test clip type (``by="clip_types"``, in ``episodes.clips.CLIP_TYPES``'s order).

    ``md`` and ``html`` show ``MAE / tau_a`` per cell (``-`` where a method has no such column);
    ``csv`` has one column per number (empty where missing).
    """
    from episodes.clips import CLIP_TYPES

    order = GROUP_ORDER if by == "groups" else CLIP_TYPES
    groups = [g for g in order if any(g in m.get(by, {}) for _, m in rows)]
    groups += sorted({g for _, m in rows for g in m.get(by, {})} - set(groups))
    rows = [(name, dict(m, groups=m.get(by, {}))) for name, m in rows]
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["method"] + [f"{g}_{k}" for g in groups for k in ("mae", "tau_a")] + ["mae", "tau_a", "sigma_view"])
        for name, m in rows:
            w.writerow([name] + [_num(m["groups"].get(g, {}).get(k)) for g in groups
                                 for k in ("mae", "tau_a")] + [_num(m.get(k)) for k in ("mae", "tau_a", "sigma_view")])
        return buf.getvalue()
    header = ["method"] + groups + ["all", "sigma_view"]
    body = []
    for name, m in rows:
        cells = []
        for g in groups:
            s = m["groups"].get(g)
            cells.append("-" if s is None or s.get("mae") is None else f"{s['mae']:.4f} / {_num(s['tau_a'], 3)}")
        sv = m.get("sigma_view")
        sv = "-" if sv is None or not np.isfinite(sv) else f"{sv:.4f}"
        body.append([name] + cells + [f"{_num(m.get('mae'))} / {_num(m.get('tau_a'), 3)}", sv])
    if fmt == "html":
        e = html.escape
        lines = ["<table>", "<tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>"]
        lines += ["<tr>" + f"<td>{e(r[0])}</td>" + "".join(f"<td class='num'>{e(c)}</td>" for c in r[1:]) + "</tr>"
                  for r in body]
        return "\n".join(lines + ["</table>"]) + "\n"
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines) + "\n"


def plot_clips(metrics: dict, path: str | Path, *, max_clips: int = 6, title: str = "") -> None:
    """Per-frame prediction against label for a few labeled clips (like the paper's Figure 3)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rigtools.io import atomic_path

    clips = [c for c in metrics["per_clip"] if c["label"] is not None][:max_clips]
    if not clips:
        return
    cols = min(3, len(clips))
    rows = (len(clips) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
    for ax, c in zip(axes.flat, clips):
        ax.plot(c["label"], "k--", label="label")
        ax.plot(c["pred"], "C0-", label="prediction")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{c['episode']} [{'+'.join(c['views'])}]", fontsize=8)
        ax.set_xlabel("step")
    for ax in list(axes.flat)[len(clips):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def json_safe(x):
    """NaN and infinities as null (JSON has no NaN), recursively."""
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def metrics_beside(path: str | Path) -> dict[str, Path]:
    """The files ``write_metrics`` writes beside METRICS.json: ``{".md", ".csv", ".png"}`` to paths
    (r1.late.json -> r1.late.md, not r1.md)."""
    path = Path(path)
    return {ext: path.with_name(path.stem + ext) for ext in (".md", ".csv", ".png")}


def write_metrics(path: str | Path, metrics: dict, *, name: str = "model") -> None:
    """METRICS.json plus METRICS.md / METRICS.csv tables and METRICS.png curves beside it."""
    from rigtools.io import write_text_atomic

    path = Path(path)
    beside = metrics_beside(path)
    write_text_atomic(path, json.dumps(json_safe(metrics)))
    write_text_atomic(beside[".md"], results_table([(name, metrics)], fmt="md"))
    write_text_atomic(beside[".csv"], results_table([(name, metrics)], fmt="csv"))
    plot_clips(metrics, beside[".png"], title=name)
