"""The loader used by training and evaluation: episodes of a dataset folder as model inputs.

A dataset folder holds ``dataset.json`` (made by ``data sim`` / ``data import-*``) and one
episode folder per execution. ``DatasetStore`` decodes an episode's views once (PNG or mp4),
resizes them to the model's input (``rigtools.resize``: a square stretch for our models, Qwen's
aspect-keeping ``smart`` resize for Robometer checkpoints, as ``predict``), computes the token rays of every
frame (per frame for moving cameras) and keeps the result in a bounded in-memory cache, optionally
backed by a cache folder of ``.npz`` files (never inside the dataset: inputs are not modified).

Shapes: frames (T, V, 3, H, W) float32 in [0, 1] (H = W = S for ``square``); rays (T, V, N, 6) float32; progress (T,)
float32 (NaN when unlabeled); labeled: bool.
"""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from rigtools.episode import Episode, read_episode
from rigtools.errors import InputError, first_repeated
from rigtools.rays import camera_token_rays
from rigtools.resize import ResizeMode, input_hw, resize_frames


@dataclass(frozen=True)
class EpisodeEntry:
    """One episode of a dataset manifest."""

    name: str
    split: str
    outcome: str
    labeled: bool
    execution: str
    path: Path


@dataclass
class EpisodeData:
    """An episode's decoded model inputs (all views, all frames).

    Attributes:
        frames: (T, V, H, W, 3) uint8 (resized).
        rays: (T, V, N, 6) float32.
        progress: (T,) float32, NaN where unlabeled.
        views: (V,) view names; groups: view -> camera group.
    """

    name: str
    task: str
    views: list[str]
    groups: dict[str, str]
    frames: np.ndarray
    rays: np.ndarray
    progress: np.ndarray
    outcome: str
    timestamps: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def labeled(self) -> bool:
        return bool(np.all(np.isfinite(self.progress)))

    def view_index(self, views: Sequence[str]) -> list[int]:
        missing = [v for v in views if v not in self.views]
        if missing:
            raise InputError(f"episode {self.name} has no view(s) {', '.join(missing)} (it has {', '.join(self.views)})")
        return [self.views.index(v) for v in views]


def read_manifest(root: str | Path) -> list[EpisodeEntry]:
    """The episodes of a dataset folder (from ``dataset.json``; else every episode folder, split train)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("is not a dataset folder", source=root)
    path = root / "dataset.json"
    if path.is_file():
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"invalid JSON: {exc}", source=path) from None
        eps = d.get("episodes")
        if not isinstance(eps, list):
            raise InputError("has no episode list", source=path, key="episodes")
        for k, e in enumerate(eps):
            if not (isinstance(e, dict) and isinstance(e.get("name"), str) and e["name"]):
                raise InputError(f"entry {k} must be a mapping with a name (the episode's folder), got {e!r:.60}",
                                 source=path, key="episodes")
        twice = first_repeated(e["name"] for e in eps)
        if twice is not None:                              # it would count twice in every metric
            raise InputError(f"episode {twice} listed twice", source=path, key="episodes")
        out = []
        for e in eps:
            if not (root / e["name"] / "episode.json").is_file():
                raise InputError(f"lists episode '{e['name']}' but its folder is missing or incomplete "
                                 "(re-run the command that made the dataset to resume it)", source=path)
            out.append(EpisodeEntry(e["name"], e.get("split", "train"), e.get("outcome", "demo"),
                                    bool(e.get("labeled", True)), e.get("execution", e["name"]), root / e["name"]))
        if not out:
            raise InputError("lists no episodes (was the dataset finished?)", source=path)
        return out
    folders = sorted(p for p in root.iterdir() if (p / "episode.json").is_file())
    if not folders:
        raise InputError("has neither dataset.json nor episode folders", source=root)
    out = []
    for p in folders:
        ep = read_episode(p)
        out.append(EpisodeEntry(p.name, str(ep.meta.get("split", "train")), ep.outcome, ep.progress is not None,
                                str(ep.meta.get("execution", p.name)), p))
    return out


def decode_episode(episode: Episode, *, image_size: int = 256, resize: ResizeMode = "square",
                   views: Sequence[str] | None = None) -> EpisodeData:
    """Decode, resize (``rigtools.resize``, as ``predict`` does) and compute rays for an episode's
    views; with ``smart`` the views must share one input size."""
    views = list(views or episode.views)
    frames, rays, sizes = [], [], {}
    for v in views:
        ev = episode.cameras[v]
        imgs = episode.frames(v)
        if resize == "smart" and (imgs.shape[2], imgs.shape[1]) != (ev.camera.width, ev.camera.height):
            raise InputError(f"view '{v}' frames are {imgs.shape[2]}x{imgs.shape[1]}, the camera is "
                             f"{ev.camera.width}x{ev.camera.height}", source=episode.path)
        hw = sizes[v] = input_hw(ev.camera, resize=resize, image_size=image_size)
        frames.append(resize_frames(imgs, hw, resize=resize))
        try:
            r = camera_token_rays(ev.camera, ev.T_world_cam, image_size=hw)  # (T, N, 6)
        except ValueError as exc:
            raise InputError(str(exc), source=episode.path, camera=v) from None
        rays.append(np.asarray(r, dtype=np.float32))
    if len(set(sizes.values())) > 1:
        raise InputError("views resize to different model inputs (" + ", ".join(f"{v} {h}x{w}" for v, (h, w) in
                                                                             sizes.items())
                         + "); the smart resize needs one camera size per episode", source=episode.path)
    progress = (np.full(episode.T, np.nan, np.float32) if episode.progress is None
                else episode.progress.astype(np.float32))
    groups = {v: str((episode.meta.get("groups") or {}).get(v, v)) for v in views}
    return EpisodeData(name=episode.path.name, task=episode.task, views=views, groups=groups,
                       frames=np.stack(frames, axis=1), rays=np.stack(rays, axis=1), progress=progress,
                       outcome=episode.outcome, timestamps=episode.timestamps, meta=episode.meta)


class DatasetStore:
    """Episodes of one dataset folder, decoded on demand and cached.

    Args:
        root: dataset folder.
        image_size: model input size S (``square``).
        resize: ``square`` (S x S) or ``smart`` (Qwen's aspect-keeping size, Robometer checkpoints);
            ``backbone_defaults(backbone).resize`` is a checkpoint's.
        cache_items: episodes kept in memory.
        cache_dir: optional folder for decoded ``.npz`` files (keyed by path, mtime, resize and size S).
    """

    def __init__(self, root: str | Path, *, image_size: int = 256, resize: ResizeMode = "square",
                 cache_items: int = 64, cache_dir: str | Path | None = None):
        self.root = Path(root)
        self.entries = read_manifest(self.root)
        self.by_name = {e.name: e for e in self.entries}
        self.image_size = image_size
        self.resize = resize
        self.cache_items = cache_items
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self._cache: OrderedDict[str, EpisodeData] = OrderedDict()

    def split(self, name: str) -> list[EpisodeEntry]:
        return [e for e in self.entries if e.split == name]

    def _disk_key(self, entry: EpisodeEntry) -> Path:
        stamp = (entry.path / "episode.json").stat().st_mtime_ns
        h = hashlib.sha256(f"{entry.path.resolve()}:{stamp}:{self.resize}:{self.image_size}".encode()).hexdigest()[:24]
        return self.cache_dir / f"{entry.name}-{h}.npz"

    def load(self, name: str) -> EpisodeData:
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        entry = self.by_name[name]
        episode = read_episode(entry.path)
        data = None
        if self.cache_dir is not None:
            key = self._disk_key(entry)
            if key.is_file():
                z = np.load(key)
                data = EpisodeData(name=name, task=episode.task, views=list(episode.views),
                                   groups={v: str((episode.meta.get("groups") or {}).get(v, v)) for v in episode.views},
                                   frames=z["frames"], rays=z["rays"], progress=z["progress"], outcome=episode.outcome,
                                   timestamps=episode.timestamps, meta=episode.meta)
        if data is None:
            data = decode_episode(episode, image_size=self.image_size, resize=self.resize)
            if self.cache_dir is not None:
                from rigtools.io import atomic_path
                self.cache_dir.mkdir(parents=True, exist_ok=True)
                with atomic_path(self._disk_key(entry)) as tmp:
                    with open(tmp, "wb") as f:
                        np.savez(f, frames=data.frames, rays=data.rays, progress=data.progress)
        self._cache[name] = data
        while len(self._cache) > self.cache_items:
            self._cache.popitem(last=False)
        return data


@dataclass(frozen=True)
class Clip:
    """Model inputs of one clip.

    Attributes:
        frames: (T, V, 3, H, W) float32 in [0, 1]; rays: (T, V, N, 6) float32;
        progress: (T,) float32 (NaN unlabeled); labeled: bool; name, views, groups: provenance.
    """

    name: str
    views: tuple[str, ...]
    groups: tuple[str, ...]
    frames: np.ndarray
    rays: np.ndarray
    progress: np.ndarray
    labeled: bool
    order: np.ndarray
    task: str


def make_clip(data: EpisodeData, *, views: Sequence[str], order: np.ndarray | None = None) -> Clip:
    """A clip of ``data``'s views at displayed frames ``order`` (labels follow the displayed frame)."""
    order = np.arange(len(data.progress)) if order is None else np.asarray(order, dtype=np.int64)
    idx = data.view_index(views)
    frames = data.frames[order][:, idx]                                      # (T, V, H, W, 3)
    frames = np.ascontiguousarray(frames.transpose(0, 1, 4, 2, 3), dtype=np.float32) / 255.0  # (T, V, 3, H, W)
    return Clip(name=data.name, views=tuple(views), groups=tuple(data.groups[v] for v in views), frames=frames,
                rays=np.ascontiguousarray(data.rays[order][:, idx]), progress=data.progress[order].copy(),
                labeled=data.labeled, order=order, task=data.task)


def iter_clips(store: DatasetStore, *, split: str, views: Sequence[str] | None = None,
               pair_with: str | None = None) -> Iterator[Clip]:
    """Every (episode, view) clip of a split in order, for evaluation.

    Args:
        views: views to use (default: all of each episode), each as a single-view clip, or
            paired with ``pair_with`` (a two-view clip ``(view, pair_with)``, the paper's battery
            camera + canonical camera).
    """
    for entry in store.split(split):
        data = store.load(entry.name)
        for v in views or data.views:
            if v not in data.views or v == pair_with:
                continue
            yield make_clip(data, views=[v] if pair_with is None else [v, pair_with])
