"""Score every episode of a dataset (``anyview score``): per-frame progress, predicted success,
a ranking, flags for likely failures and for progress that stalls or goes backwards, and, for a
LeRobot dataset, the per-frame progress file LeRobot's reward-aligned behaviour cloning reads.

Per-frame progress is ``anyview predict``'s (``adapter.predict.predict_episode``, the same code
path), or with ``window`` K, frame t's from K frames spread over 0..t (cost linear in length). The rules (``ScoreRules``), on an episode's progress ``p`` (T,):

- success score (``success_rule``): ``last``, ``p[-1]``, the progress at the last frame (the default;
  the model has no success head), or ``mean`` / ``max`` of ``p`` over the last ``success_frames``
  frames (all of them when the episode is shorter); predicted success when it is at least
  ``success_threshold``; a *likely failure* otherwise.
- *stalls*: over the last ``stall_fraction`` of the episode (``p[-1] - p[floor((T - 1) (1 - f))]``,
  at least one frame interval) progress gains less than ``stall_gain``
  while the episode ends below ``success_threshold`` (a finished task may plateau at 1).
- *goes backwards*: somewhere progress falls more than ``backward_drop`` below its running
  maximum, ``max_t (max_{s<=t} p_s - p_t)``.

Outputs (SCORES_DIR): ``episodes/<name>.json`` (one per episode, written atomically and skipped
when present, so an interrupted run resumes), ``ranking.csv`` / ``ranking.json`` (episodes by
success score, best first), ``curves.png``, ``index.html``, ``score.json`` (the settings), and for
``--lerobot`` ``rabc_progress.parquet``: columns ``index``, ``episode_index``, ``frame_index``
(int64) and ``progress_sparse`` (float32), schema metadata ``reward_model_path``, as LeRobot's
``rewards/robometer/compute_rabc_weights.py`` writes it.
"""

from __future__ import annotations

import csv
import html
import io
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from rigtools.errors import InputError

RABC_FILE = "rabc_progress.parquet"
RABC_COLUMNS = (("index", "int64"), ("episode_index", "int64"), ("frame_index", "int64"),
                ("progress_sparse", "float32"))
RABC_METADATA_KEY = b"reward_model_path"
SuccessRule = Literal["last", "mean", "max"]
SUCCESS_RULES: tuple[str, ...] = ("last", "mean", "max")
RANKING_COLUMNS = ("rank", "episode", "frames", "success_score", "predicted_success", "likely_failure", "stalls",
                   "goes_backwards", "max_progress", "largest_drop", "final_gain", "outcome", "task")


@dataclass(frozen=True)
class ScoreRules:
    """Thresholds of the success rule and the flags (module docstring)."""

    success_threshold: float = 0.5
    stall_fraction: float = 0.25
    stall_gain: float = 0.02
    backward_drop: float = 0.1
    success_rule: SuccessRule = "last"
    success_frames: int = 3


def success_rule_text(rules: ScoreRules) -> str:
    """What the success score is, in words (``--help``, the command's output, the HTML page)."""
    if rules.success_rule == "last":
        return "progress at the last frame"
    return f"{rules.success_rule} of the progress over the last {rules.success_frames} frames"


def success_score(progress: np.ndarray, rules: ScoreRules) -> float:
    """An episode's success score by ``rules.success_rule`` (module docstring).

    Args:
        progress: (T,) per-frame progress, T >= 1.
    """
    p = np.asarray(progress, dtype=np.float64)
    if rules.success_rule == "last":
        return float(p[-1])
    tail = p[-min(rules.success_frames, len(p)):]
    return float(tail.mean() if rules.success_rule == "mean" else tail.max())


def rules_text(rules: ScoreRules) -> str:
    """The rules in one paragraph (``--help``, the HTML page)."""
    r = rules
    return (f"success score = {success_rule_text(r)}; predicted success when >= {r.success_threshold:g}, else a "
            f"likely failure; stalls: progress gains < {r.stall_gain:g} over the last fraction "
            f"{r.stall_fraction:g} of the "
            f"frames and ends below {r.success_threshold:g}; goes backwards: progress falls more than "
            f"{r.backward_drop:g} below its running maximum")


def episode_summary(progress: np.ndarray, rules: ScoreRules) -> dict:
    """Success score and flags of one episode.

    Args:
        progress: (T,) per-frame progress.

    Returns:
        ``success_score``, ``predicted_success``, ``likely_failure``, ``stalls``, ``goes_backwards``,
        ``max_progress``, ``largest_drop`` (below the running maximum), ``final_gain`` (over the
        last ``stall_fraction`` of the frames).
    """
    p = np.asarray(progress, dtype=np.float64)
    if p.ndim != 1 or len(p) == 0:
        raise ValueError(f"progress must be (T,) with T >= 1, got shape {p.shape}")
    score = success_score(p, rules)
    success = score >= rules.success_threshold
    drop = float(np.max(np.maximum.accumulate(p) - p))
    start = max(0, min(len(p) - 2, int(np.floor((len(p) - 1) * (1 - rules.stall_fraction)))))  # >= 1 interval
    gain = float(p[-1] - p[start])
    return {"success_score": score, "predicted_success": bool(success), "likely_failure": not success,
            "stalls": bool(gain < rules.stall_gain and not success), "goes_backwards": bool(drop > rules.backward_drop),
            "max_progress": float(p.max()), "largest_drop": drop, "final_gain": gain}


def ranking(results: list[dict]) -> list[dict]:
    """Rows of the ranking table (``RANKING_COLUMNS``), best success score first (ties by name)."""
    order = sorted(results, key=lambda r: (-r["summary"]["success_score"], r["episode"]))
    rows = []
    for k, r in enumerate(order, start=1):
        s = r["summary"]
        rows.append({"rank": k, "episode": r["episode"], "frames": len(r["progress"]), **{c: s[c] for c in (
            "success_score", "predicted_success", "likely_failure", "stalls", "goes_backwards", "max_progress",
            "largest_drop", "final_gain")}, "outcome": r.get("outcome", ""), "task": r.get("task", "")})
    return rows


def ranking_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(RANKING_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def rabc_table(results: list[dict], *, reward_model_path: str):
    """The RA-BC progress table (pyarrow) of LeRobot-imported episodes: one row per frame.

    Each result needs ``lerobot_episode``, ``lerobot_index`` (T,) and ``frames_kept`` (T,)
    besides its ``progress`` (T,).
    """
    import pyarrow as pa

    cols: dict[str, list] = {name: [] for name, _ in RABC_COLUMNS}
    for r in sorted(results, key=lambda r: r["lerobot_episode"]):
        n = len(r["progress"])
        if len(r["lerobot_index"]) != n or len(r["frames_kept"]) != n:
            raise ValueError(f"episode {r['episode']}: {n} progress values for {len(r['lerobot_index'])} frames")
        cols["index"] += list(r["lerobot_index"])
        cols["episode_index"] += [int(r["lerobot_episode"])] * n
        cols["frame_index"] += list(r["frames_kept"])
        cols["progress_sparse"] += list(r["progress"])
    table = pa.table({name: pa.array(np.asarray(cols[name], dtype=dtype)) for name, dtype in RABC_COLUMNS})
    return table.replace_schema_metadata({RABC_METADATA_KEY: reward_model_path.encode()})


# ---- IO -----------------------------------------------------------------------------------------

def run_settings(*, checkpoint: str | Path, data: str | Path, views, rules: ScoreRules, sequence=None, resize=None,
                 extra: dict | None = None) -> dict:
    """What decides a scores folder (``score.json``): a rerun with other settings is refused. The
    checkpoint's files are fingerprinted (``tree_fingerprint``), and the data's: a dataset folder by
    its manifest (each episode is fingerprinted with its scores, ``score_dataset``, so one fixed
    episode is scored again alone), a LeRobot recording whole (it is imported once). A checkpoint
    retrained in place is not resumed with the scores of the old one."""
    from rigtools.io import tree_fingerprint

    rule = asdict(rules)
    if rules.success_rule == "last":             # the default: folders written before the rule existed resume
        del rule["success_rule"], rule["success_frames"]
    manifest = Path(data) / "dataset.json"
    return {"version": 1, "checkpoint": str(Path(checkpoint).resolve()), "data": str(Path(data).resolve()),
            "views": views, "sequence": sequence, "resize": resize, "rules": rule, **(extra or {}),
            "fingerprints": {"checkpoint": tree_fingerprint(checkpoint),
                             "data": tree_fingerprint(manifest if manifest.is_file() else data)}}


def prepare_out(out: Path, settings: dict) -> None:
    """Create SCORES_DIR, or resume one made by the same settings (``score.json``)."""
    from rigtools.io import write_text_atomic

    record = out / "score.json"
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", source=out)
    if record.is_file():
        try:
            old = json.loads(record.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"invalid JSON: {exc}", source=record) from None
        if "fingerprints" not in old:        # written before fingerprints existed: the other settings decide
            settings = {k: v for k, v in settings.items() if k != "fingerprints"}
        if old != settings:
            diff = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
            if diff == ["fingerprints"] and isinstance(old.get("fingerprints"), dict):
                diff = [f"the {k}'s files changed since" for k in sorted(settings["fingerprints"])
                        if old["fingerprints"].get(k) != settings["fingerprints"][k]]
            raise InputError(f"was written with other settings ({', '.join(diff)}); use a new --out to score "
                             "again", source=record)
        # a run killed while writing leaves its temporary behind (``atomic_path``: ".NAME.XXXX.tmp.json"):
        # never a result, and only this command writes into its own scores folder
        for stale in (out / "episodes").glob(".*.json.*.tmp.json"):
            stale.unlink()
        return
    if out.is_dir() and any(out.iterdir()):
        raise InputError("is a non-empty folder that is not a scores folder (no score.json); use a new --out",
                         source=out)
    if not out.parent.is_dir():
        raise InputError("output folder's parent does not exist", source=out.parent)
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    write_text_atomic(record, json.dumps(settings, indent=1))


def score_dataset(model, data: str | Path, out: str | Path, *, views: list[str] | None = None, rig=None,
                  rules: ScoreRules = ScoreRules(), sequence=None, resize=None, tokenizer=None,
                  window: int | None = None, progress: bool = False) -> list[dict]:
    """Score every episode of a dataset folder into ``out`` (made by ``prepare_out``), skipping
    the episodes already scored there; returns the results (per episode: ``episode``, ``task``,
    ``outcome``, ``progress``, ``per_view``, ``views``, ``settings``, ``summary``, and for an
    imported LeRobot episode ``lerobot_episode``, ``lerobot_index``, ``frames_kept``).

    ``window``: None scores each episode in one causal forward (``predict_episode``, the numbers of
    ``anyview predict``); K scores frame t from K frames spread over 0..t
    (``predict_episode_windows``: cost linear in the episode's length, for long recordings)."""
    from tqdm import tqdm

    from adapter.predict import predict_episode, predict_episode_windows
    from episodes.loader import read_manifest
    from rigtools.episode import read_episode
    from rigtools.io import tree_fingerprint, write_text_atomic

    out = Path(out)
    entries = read_manifest(data)
    results, scored_frames, busy_s = [], 0, 0.0
    bar = tqdm(entries, desc="score", unit="ep", disable=not progress)
    episodes = {e.name: read_episode(e.path) for e in entries}   # every episode.json checked before any scoring
    for entry in bar:
        path = out / "episodes" / f"{entry.name}.json"
        stamp = tree_fingerprint(entry.path)
        if path.is_file():                                   # resumed: scored before the interruption
            try:
                done = json.loads(path.read_text())
                if done.get("fingerprint", stamp) == stamp:   # else the episode changed since: score it again
                    results.append(done)
                    continue
            except (json.JSONDecodeError, UnicodeDecodeError):
                pass                                         # written atomically, so damaged since: score it again
        episode = episodes[entry.name]
        t0 = time.perf_counter()
        kwargs = dict(views=views, rig=rig, sequence=sequence, resize=resize, tokenizer=tokenizer)
        pred = (predict_episode(model, episode, **kwargs) if window is None
                else predict_episode_windows(model, episode, window=window, **kwargs))
        busy_s += time.perf_counter() - t0
        scored_frames += episode.T
        result = dict(pred, episode=entry.name, task=episode.task, outcome=episode.outcome, fingerprint=stamp,
                      summary=episode_summary(np.asarray(pred["progress"]), rules),
                      **{k: episode.meta[k] for k in ("lerobot_episode", "lerobot_index", "frames_kept")
                         if k in episode.meta})
        write_text_atomic(path, json.dumps(result))
        results.append(result)
        bar.set_postfix(frames_per_s=f"{scored_frames / max(busy_s, 1e-9):.2f}")
    return results


def plot_curves(results: list[dict], path: str | Path, *, rules: ScoreRules, max_curves: int = 40) -> None:
    """Every episode's progress over normalised time (up to ``max_curves``: the best and the
    worst by success score), likely failures in red."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rigtools.io import atomic_path

    order = sorted(results, key=lambda r: -r["summary"]["success_score"])
    if len(order) > max_curves:
        order = order[:max_curves // 2] + order[-(max_curves - max_curves // 2):]
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in order:
        p = np.asarray(r["progress"])
        x = np.linspace(0, 1, len(p)) if len(p) > 1 else np.zeros(1)
        bad = r["summary"]["likely_failure"]
        ax.plot(x, p, color="C3" if bad else "C0", alpha=0.8 if bad else 0.5, lw=1)
    ax.axhline(rules.success_threshold, color="k", ls=":", lw=1)
    ax.set_xlabel("fraction of the episode")
    ax.set_ylabel("predicted progress")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(f"{len(results)} episodes (red: likely failures)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def html_page(rows: list[dict], *, rules: ScoreRules, title: str) -> str:
    e = html.escape
    head = "".join(f"<th>{e(c)}</th>" for c in RANKING_COLUMNS)
    body = []
    for r in rows:
        cls = " class='bad'" if r["likely_failure"] or r["stalls"] or r["goes_backwards"] else ""
        cells = "".join(f"<td>{e(f'{r[c]:.3f}' if isinstance(r[c], float) else str(r[c]))}</td>"
                        for c in RANKING_COLUMNS)
        body.append(f"<tr{cls}>{cells}</tr>")
    return ("<!doctype html><html><head><meta charset='utf-8'><title>" + e(title) + "</title><style>"
            "body{font-family:sans-serif}td,th{padding:2px 6px;border-bottom:1px solid #ddd}tr.bad{background:#fdd}"
            "</style></head><body><h1>" + e(title) + "</h1><p>" + e(rules_text(rules)) + "</p>"
            "<img src='curves.png' alt='progress curves'><table><tr>" + head + "</tr>" + "".join(body)
            + "</table></body></html>\n")


def write_outputs(results: list[dict], out: str | Path, *, rules: ScoreRules, reward_model_path: str | None = None,
                  title: str = "anyview score") -> dict:
    """ranking.csv / ranking.json, curves.png, index.html and (``reward_model_path`` given) the
    RA-BC parquet; returns the paths written."""
    from rigtools.io import atomic_path, write_text_atomic

    out = Path(out)
    rows = ranking(results)
    write_text_atomic(out / "ranking.csv", ranking_csv(rows))
    write_text_atomic(out / "ranking.json", json.dumps({"rules": asdict(rules), "episodes": rows}, indent=1))
    plot_curves(results, out / "curves.png", rules=rules)
    write_text_atomic(out / "index.html", html_page(rows, rules=rules, title=title))
    paths = {k: out / k for k in ("ranking.csv", "ranking.json", "curves.png", "index.html")}
    if reward_model_path is not None:
        import pyarrow.parquet as pq

        table = rabc_table(results, reward_model_path=reward_model_path)
        with atomic_path(out / RABC_FILE) as tmp:
            pq.write_table(table, tmp)
        paths[RABC_FILE] = out / RABC_FILE
    return paths
