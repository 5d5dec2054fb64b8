"""Calibration-error sweeps: how progress accuracy degrades when the cameras' calibration is wrong.

The model sees the same images but rays from a perturbed camera. Each kind perturbs every view
of every episode the way ``anyview rig perturb`` does (exact magnitude, random direction):
``rot_deg`` rotates the camera about its centre, ``trans_mm`` moves its centre, ``focal_pct``
scales fx and fy, ``principal_px`` shifts cx, cy; ``covariance`` draws from the rig's calibration
covariance (the scale multiplies its standard deviations). A perturbation is drawn once per
camera and seed and applied to all episodes (a calibration error belongs to the camera), in the
camera's own frame: ``T_world_cam' = T_world_cam @ Delta`` (for a mounted camera that is exactly
a perturbed ``T_link_cam``; for a fixed one the same distribution as rig perturb's).
Magnitude 0 reproduces the plain evaluation exactly.

The error budget (``error_budget``): per kind, the largest swept magnitude whose mean MAE cost
over magnitude 0 (mean over seeds) stays below a threshold at that magnitude and every smaller
one, with a bootstrap interval over seeds, and how many times the rig's own calibration sigma fits
inside it.
"""

from __future__ import annotations

import csv
import io
import json
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from episodes.loader import DatasetStore, EpisodeData
from rigtools.camera import Camera
from rigtools.errors import InputError
from rigtools.perturb import Perturbation, covariance_of, perturb_camera, sample_camera_from_covariance
from rigtools.rays import camera_token_rays
from rigtools.resize import input_hw
from rigtools.rig import Rig, RigCamera
from rigtools.se3 import invert

KINDS = ("rot_deg", "trans_mm", "focal_pct", "principal_px", "covariance")
# from calibration-sized errors up to ones that break a model (tens of deg, hundreds of mm, tens of %)
DEFAULT_MAGNITUDES = {"rot_deg": (0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 45.0),
                      "trans_mm": (0.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0),
                      "focal_pct": (0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0),
                      "principal_px": (0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)}
DEFAULT_BUDGET_THRESHOLD = 0.01

CameraFn = Callable[[str, Camera, np.ndarray], tuple[Camera, np.ndarray]]


def camera_rng(seed: int, camera: str) -> np.random.Generator:
    """One stream per (seed, camera name): the same camera gets the same error in every episode."""
    return np.random.default_rng([seed, zlib.crc32(camera.encode())])


def perturbation_fn(kind: str, magnitude: float, seed: int, *, rig: Rig | None = None) -> CameraFn:
    """A function (view, camera, T_world_cam (T, 4, 4)) -> perturbed (camera, T_world_cam)."""
    cache: dict[str, tuple[Camera, np.ndarray]] = {}

    def delta(view: str, cam: Camera) -> tuple[Camera, np.ndarray]:
        if view in cache:
            return cache[view]
        rng = camera_rng(seed, view)
        if kind == "covariance":
            if rig is None or view not in rig.cameras or covariance_of(rig.cameras[view]) is None:
                raise InputError(f"camera '{view}' has no calibration.covariance in the rig (needed for "
                                 "--covariance-scale)", source=None if rig is None else rig.source)
            rc = rig.cameras[view]
            new = sample_camera_from_covariance(rc, rng, scale=magnitude)
            D = invert(rc.T_parent_cam) @ new.T_parent_cam
            K = cam.K + (new.camera.K - rc.camera.K)
            dist = cam.dist + (new.camera.dist - rc.camera.dist) if len(cam.dist) == len(rc.camera.dist) else cam.dist
            out = (Camera(cam.width, cam.height, cam.model, K, dist), D)
        else:
            p = Perturbation(**{kind: float(magnitude)})
            new = perturb_camera(RigCamera(name=view, camera=cam, T_world_cam=np.eye(4)), p, rng)
            out = (new.camera, new.T_world_cam)
        cache[view] = out
        return out

    def fn(view: str, cam: Camera, T_world_cam: np.ndarray):
        cam2, D = delta(view, cam)
        return cam2, T_world_cam @ D

    return fn


class PerturbedStore:
    """A DatasetStore view whose rays come from perturbed cameras (frames shared, unchanged)."""

    def __init__(self, store: DatasetStore, fn: CameraFn):
        self.store, self.fn = store, fn
        self.root, self.entries = store.root, store.entries
        self._rays: dict[str, np.ndarray] = {}

    def split(self, name: str):
        return self.store.split(name)

    def load(self, name: str) -> EpisodeData:
        from rigtools.episode import read_episode

        data = self.store.load(name)
        if name not in self._rays:
            ep = read_episode(self.store.by_name[name].path)
            rays = []
            for v in data.views:
                ev = ep.cameras[v]
                # the input size of the unperturbed camera (the pixels do not change), its stretch
                # applied to the perturbed one by camera_token_rays (Camera.resized)
                hw = input_hw(ev.camera, resize=self.store.resize, image_size=self.store.image_size)
                cam, T = self.fn(v, ev.camera, ev.T_world_cam)
                rays.append(np.asarray(camera_token_rays(cam, T, image_size=hw), dtype=np.float32))
            self._rays[name] = np.stack(rays, axis=1)                         # (T, V, N, 6)
        return replace(data, rays=self._rays[name])


@dataclass(frozen=True)
class SweepSpec:
    magnitudes: dict[str, tuple[float, ...]]
    seeds: int = 3


def calibration_sigmas(rig: Rig | None) -> dict[str, float]:
    """The rig's own calibration uncertainty in sweep units (mean over cameras with a covariance)."""
    if rig is None:
        return {}
    acc: dict[str, list[float]] = {}
    for rc in rig.cameras.values():
        got = covariance_of(rc)
        if got is None:
            continue
        names, M = got
        var = dict(zip(names, np.diag(M)))
        if all(k in var for k in ("rx", "ry", "rz")):
            acc.setdefault("rot_deg", []).append(float(np.degrees(np.sqrt(sum(var[k] for k in ("rx", "ry", "rz"))))))
        if all(k in var for k in ("tx", "ty", "tz")):
            acc.setdefault("trans_mm", []).append(float(1e3 * np.sqrt(sum(var[k] for k in ("tx", "ty", "tz")))))
        if "fx" in var:
            acc.setdefault("focal_pct", []).append(float(100 * np.sqrt(var["fx"]) / rc.camera.K[0, 0]))
        if "cx" in var and "cy" in var:
            acc.setdefault("principal_px", []).append(float(np.sqrt(var["cx"] + var["cy"])))
        acc.setdefault("covariance", []).append(1.0)
    return {k: float(np.mean(v)) for k, v in acc.items()}


def run_sweep(model, store: DatasetStore, eval_spec, spec: SweepSpec, *, rig: Rig | None = None,
              progress: bool = True, baselines=None) -> dict:
    """Evaluate every (kind, magnitude, seed); magnitude 0 is the plain evaluation (computed once).

    Args:
        baselines: fitted image-free baselines (``experiments.baselines``): the clock's MAE on the
            same clips is recorded (``clock_mae``; rays do not change it).

    Returns:
        ``{"rows": [{kind, magnitude, seed, mae, tau_a}], "baseline": metrics, "sigma": {...},
        "clock_mae": float or None}``.
    """
    from tqdm import tqdm

    from .evaluate import evaluate

    baseline = evaluate(model, store, eval_spec, baselines=baselines)
    jobs = [(k, m, s) for k, mags in spec.magnitudes.items() for m in mags for s in range(spec.seeds)]
    rows = []
    for kind, mag, seed in tqdm(jobs, desc="sweep", unit="eval", disable=not progress):
        if mag == 0:
            m = baseline
        else:
            try:
                m = evaluate(model, PerturbedStore(store, perturbation_fn(kind, mag, seed, rig=rig)), eval_spec)
            except ValueError as exc:   # e.g. a lens model that cannot be inverted after a large error
                raise InputError(f"the sweep's {kind} {mag:g} (seed {seed}) gives unusable cameras: {exc}; "
                                 "sweep smaller magnitudes", source=store.root) from None
        rows.append({"kind": kind, "magnitude": float(mag), "seed": seed, "mae": m["mae"], "tau_a": m["tau_a"]})
    clock = baseline.get("baselines", {}).get("clock", {}).get("mae")
    return {"rows": rows, "baseline": {k: baseline[k] for k in ("mae", "tau_a", "sigma_view", "clips", "groups")},
            "sigma": calibration_sigmas(rig), "clock_mae": None if clock is None else float(clock)}


def _budget_from_costs(mags: np.ndarray, cost: np.ndarray, threshold: float) -> float:
    """Largest of ``mags`` (ascending) up to which every ``cost`` stays below ``threshold``."""
    over = np.flatnonzero(~(cost < threshold))
    return float(mags[-1] if over.size == 0 else (mags[over[0] - 1] if over[0] > 0 else 0.0))


def error_budget(result: dict, *, threshold: float = DEFAULT_BUDGET_THRESHOLD, n_boot: int = 2000,
                 seed: int = 0, level: float = 0.95) -> dict[str, dict]:
    """The calibration-error budget of a sweep, per kind.

    The cost of (kind, magnitude, seed) is its MAE minus the MAE at magnitude 0 (the baseline
    evaluation). The budget is the largest swept magnitude ``m`` such that the mean cost over seeds
    is below ``threshold`` at ``m`` and at every smaller swept magnitude (0 when the smallest error
    already costs too much). Its interval comes from resampling the seeds with replacement (the
    same seeds for every magnitude, ``n_boot`` times) and recomputing the budget.

    Args:
        result: ``run_sweep``'s result (``rows``, ``baseline``, optional ``sigma``).
        threshold: MAE cost that an error may reach (exclusive).
        n_boot: bootstrap resamples of the seeds.
        seed: bootstrap seed.
        level: interval coverage.

    Returns:
        ``{kind: {"budget", "low", "high", "threshold", "reached", "magnitudes", "mean_cost",
        "sigma", "sigmas_inside", "clock_mae", "clock_reached_at"}}``: ``reached`` is False when no
        swept magnitude crossed the threshold (the budget is then only a lower bound); ``sigma`` is
        the rig's own calibration sigma in the kind's unit (None without one) and ``sigmas_inside``
        = budget / sigma; ``clock_reached_at`` is the smallest swept magnitude whose mean MAE is at
        or above the clock baseline's MAE (``result["clock_mae"]``; 0 when the model is no better
        than the clock unperturbed; None when it stays below it, or without a clock).
    """
    if not threshold > 0:
        raise ValueError(f"the budget threshold must be positive, got {threshold}")
    base = float(result["baseline"]["mae"])
    sigmas = result.get("sigma") or {}
    rng = np.random.default_rng(seed)
    out: dict[str, dict] = {}
    for kind in dict.fromkeys(r["kind"] for r in result["rows"]):
        rows = [r for r in result["rows"] if r["kind"] == kind]
        mags = np.array(sorted({float(r["magnitude"]) for r in rows} | {0.0}))
        seeds = sorted({r["seed"] for r in rows})
        cost = np.zeros((len(mags), len(seeds)))        # magnitude 0 costs nothing by definition
        for r in rows:
            cost[int(np.searchsorted(mags, float(r["magnitude"]))), seeds.index(r["seed"])] = float(r["mae"]) - base
        mean = cost.mean(axis=1)
        budget = _budget_from_costs(mags, mean, threshold)
        picks = rng.integers(len(seeds), size=(n_boot, len(seeds)))
        boot = [_budget_from_costs(mags, cost[:, p].mean(axis=1), threshold) for p in picks]
        lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
        sigma = sigmas.get(kind)
        clock = result.get("clock_mae")
        at_clock = None if clock is None else np.flatnonzero(base + mean >= float(clock))
        out[kind] = {"clock_mae": None if clock is None else float(clock),
                     "clock_reached_at": None if at_clock is None or at_clock.size == 0 else float(mags[at_clock[0]]),
                     "budget": budget, "low": float(lo), "high": float(hi), "threshold": float(threshold),
                     "reached": bool(np.any(~(mean < threshold))), "magnitudes": mags.tolist(),
                     "mean_cost": mean.tolist(), "sigma": None if sigma is None else float(sigma),
                     "sigmas_inside": None if not sigma else budget / float(sigma)}
    return out


def budget_json(budget: dict[str, dict]) -> dict[str, float]:
    """``budget.json`` (CONTRACT.md): ``{kind: largest magnitude within the threshold}``."""
    return {k: v["budget"] for k, v in budget.items()}


def sweep_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["kind", "magnitude", "seed", "mae", "tau_a"], lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{r[k]:.6f}" if k in ("mae", "tau_a") else r[k]) for k in w.fieldnames})
    return buf.getvalue()


UNITS = {"rot_deg": "rotation (deg)", "trans_mm": "translation (mm)", "focal_pct": "focal length (%)",
         "principal_px": "principal point (px)", "covariance": "covariance scale (sigmas)"}


def plot_sweep(result: dict, path: str | Path, *, budget: dict[str, dict] | None = None) -> None:
    """Write ``sweep_figure`` to ``path`` (PNG)."""
    from rigtools.io import atomic_path

    fig = sweep_figure(result, budget=budget)
    import matplotlib.pyplot as plt          # after sweep_figure chose the Agg backend
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def sweep_figure(result: dict, *, budget: dict[str, dict] | None = None):
    """MAE and tau_a against magnitude per kind (mean and min-max over seeds): a matplotlib figure,
    one column per kind, MAE in the top row and tau_a below.

    The rig's calibration sigma is dashed red; the clock baseline's MAE (``result["clock_mae"]``)
    is a solid grey horizontal line on the MAE panels; with ``budget`` (``error_budget``) the MAE
    panel also shows the threshold line, the budget (solid green, its seed interval shaded) and a
    title saying how far inside the budget the rig's sigma is and where the model reaches the clock.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(dict.fromkeys(r["kind"] for r in result["rows"]))
    fig, axes = plt.subplots(2, len(kinds), figsize=(3.6 * len(kinds), 5.6), squeeze=False)
    for j, kind in enumerate(kinds):
        rs = [r for r in result["rows"] if r["kind"] == kind]
        mags = sorted({r["magnitude"] for r in rs})
        b = (budget or {}).get(kind)
        for i, metric in enumerate(("mae", "tau_a")):
            vals = [[r[metric] for r in rs if r["magnitude"] == m] for m in mags]
            mean = [np.mean(v) for v in vals]
            ax = axes[i, j]
            ax.plot(mags, mean, "o-", color="C0")
            ax.fill_between(mags, [np.min(v) for v in vals], [np.max(v) for v in vals], color="C0", alpha=0.2)
            sigma = result.get("sigma", {}).get(kind)
            if sigma is not None:
                ax.axvline(sigma, color="C3", ls="--", lw=1, label="rig's calibration sigma")
            if metric == "mae" and result.get("clock_mae") is not None:
                ax.axhline(result["clock_mae"], color="0.3", lw=1.2, label=f"clock baseline ({result['clock_mae']:.3f})")
            if b is not None and metric == "mae":
                ax.axhline(result["baseline"]["mae"] + b["threshold"], color="0.5", ls=":", lw=1,
                           label=f"MAE at 0 + {b['threshold']:g}")
                ax.axvspan(b["low"], b["high"], color="C2", alpha=0.12)
                ax.axvline(b["budget"], color="C2", lw=1.5,
                           label=("budget" if b["reached"] else "budget (not reached: lower bound)"))
                where = ("no rig sigma" if not b["sigmas_inside"] else
                         f"= {b['sigmas_inside']:.1f}x the rig's sigma ({b['sigma']:.3g})")
                clock = "" if b.get("clock_mae") is None else (
                    "\nstays below the clock" if b["clock_reached_at"] is None
                    else f"\nreaches the clock at {b['clock_reached_at']:g}")
                ax.set_title(f"budget {'>= ' if not b['reached'] else ''}{b['budget']:g} "
                             f"[{b['low']:g}, {b['high']:g}]\n{where}{clock}", fontsize=8)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6)
            ax.ticklabel_format(axis="y", useOffset=False, style="plain")
            ax.set_xlabel(UNITS.get(kind, kind))
            ax.set_ylabel("MAE" if metric == "mae" else "tau_a")
            ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


SWEEP_FILES = ("sweep.csv", "sweep.json", "budget.json", "budget_interval.json", "sweep.png")


def write_sweep(out: str | Path, result: dict, *, threshold: float = DEFAULT_BUDGET_THRESHOLD) -> dict[str, dict]:
    """Write sweep.csv, sweep.json (with ``budget``), budget.json, budget_interval.json and sweep.png.

    ``budget.json`` is CONTRACT.md's ``{kind: budget}`` (numbers only, as readers expect);
    ``budget_interval.json`` holds ``error_budget``'s full record per kind (interval over seeds,
    threshold, rig sigma, the clock baseline's MAE and the magnitude at which the model reaches it).

    Returns:
        the budget record (``error_budget``).
    """
    from rigtools.io import write_text_atomic

    from .evaluate import json_safe

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    budget = error_budget(result, threshold=threshold)
    write_text_atomic(out / "sweep.csv", sweep_csv(result["rows"]))
    write_text_atomic(out / "sweep.json", json.dumps(json_safe({**result, "budget": budget}), indent=1))
    write_text_atomic(out / "budget.json", json.dumps(budget_json(budget), indent=1))
    write_text_atomic(out / "budget_interval.json", json.dumps(json_safe(budget), indent=1))
    plot_sweep(result, out / "sweep.png", budget=budget)
    return budget
