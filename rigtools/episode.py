"""Episode folders (CONTRACT.md "Episode folder"): one physical execution, all its views.

``EPISODE/episode.json`` plus ``EPISODE/<view>/000000.png ...`` (or ``EPISODE/<view>.mp4``).
Cameras are stored per view with ``T_world_cam`` as one 4x4 or a list of T 4x4 (a moving camera).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera
from .errors import InputError, first_repeated
from .io import read_image
from .rig import camera_from_file, positive_int
from .se3 import transform_problem

OUTCOMES = ("success", "recovery", "failure", "demo")
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")


def _digit_runs(name: str) -> list:
    """``frame_10`` -> ['frame_', 10, '']: text and numbers alternate, so two keys always compare."""
    import re

    return [int(s) if k % 2 else s for k, s in enumerate(re.split(r"([0-9]+)", name))]


def frame_files(folder: str | Path) -> list[Path]:
    """The frame images of a view folder in frame order.

    Names that are one number between the same text (``000000.png``, ``7.png``, times such as
    ``9.5.png``, ``frame_1.png`` ... ``frame_10.png``, ``rgb_12.25.png``) are ordered by that
    number's value: as text, ``10.png`` would come before ``2.png`` and be paired with the wrong
    timestamp and joints. Other names keep their text order only when it is also the order of the
    numbers inside them; otherwise the order is ambiguous and refused, as are two names with the
    same value (``1.png`` and ``01.png``). Hidden files (``._000000.png`` from macOS) are skipped.
    """
    import re
    from decimal import Decimal

    folder = Path(folder)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in FRAME_SUFFIXES and not p.name.startswith("."))
    parts = [re.fullmatch(r"(.*?)([0-9]+(?:\.[0-9]+)?)(\D*)", f.stem) for f in files]
    same_text = all(m is not None for m in parts) and len({(m.group(1), m.group(3)) for m in parts}) <= 1
    values = [Decimal(m.group(2)) for m in parts] if same_text else []     # exact: Unix times keep digits
    if same_text:
        order = sorted(range(len(files)), key=values.__getitem__)
        same = next(((a, b) for a, b in zip(order, order[1:]) if values[a] == values[b]), None)
        if same is not None:
            raise InputError(f"frames {files[same[0]].name} and {files[same[1]].name} have the same number: their "
                             "order is ambiguous", source=folder)
        return [files[k] for k in order]
    natural = sorted(files, key=lambda p: _digit_runs(p.name))
    if natural != files:
        a, b = next((a, b) for a, b in zip(files, natural) if a != b)
        raise InputError(f"frame order is ambiguous: {a.name} sorts before {b.name} as text, after it by number; "
                         "name frames by number (000000.png, 000001.png, ...) or by time in seconds", source=folder)
    return files


def stack_frames(frames, camera: Camera, *, view: str, source: str | Path, names: list[str] | None = None,
                 what: str = "its camera") -> np.ndarray:
    """(T, H, W, 3) of a view's frames, every one of them the camera's size (a frame of another size
    would be stretched to the model input with the wrong intrinsics).

    Args:
        names: each frame's file name, for messages (default its index).
        what: how the message names the camera (``rig camera 'wrist'``).
    """
    for k, img in enumerate(frames):
        if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
            raise InputError(f"frame {names[k] if names else k} of view '{view}' is {img.shape[1]}x{img.shape[0]}, "
                             f"{what} is {camera.width}x{camera.height}", source=source)
    return np.stack(frames)


@dataclass(frozen=True, eq=False)
class EpisodeView:
    name: str
    camera: Camera
    T_world_cam: np.ndarray          # (T, 4, 4)


@dataclass(frozen=True, eq=False)
class Episode:
    path: Path
    task: str
    views: list[str]
    timestamps: np.ndarray           # (T,)
    cameras: dict[str, EpisodeView]
    progress: np.ndarray | None      # (T,) or None when unlabeled
    outcome: str
    joints: dict | None = None
    state: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def T(self) -> int:
        return len(self.timestamps)

    def frames(self, view: str) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB frames of a view (PNG folder or mp4)."""
        import cv2

        folder = self.path / view
        video = self.path / f"{view}.mp4"
        out = []
        if folder.is_dir():
            files = frame_files(folder)
            if len(files) != self.T:
                raise InputError(f"view '{view}' has {len(files)} frames, episode.json has {self.T} timestamps",
                                 source=folder)
            for f in files:
                img = read_image(f, cv2.IMREAD_COLOR, what="frame")
                out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        elif video.is_file():
            cap = cv2.VideoCapture(str(video))
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            if len(out) != self.T:
                raise InputError(f"video has {len(out)} frames, episode.json has {self.T} timestamps", source=video)
        else:
            raise InputError(f"no frames for view '{view}' (expected a folder {view}/ or {view}.mp4)", source=self.path)
        return stack_frames(out, self.cameras[view].camera, view=view, source=self.path,
                            names=[f.name for f in files] if folder.is_dir() else None)


def _floats(value, *, key: str, source: Path, camera: str | None = None) -> np.ndarray:
    """``value`` as a float64 array (a JSON null becomes NaN, for the caller's check); text, a
    mapping or ragged lists are an InputError naming the key (numpy would read "0.1" as a number)."""
    try:
        a = np.asarray(value)
    except ValueError:                           # ragged
        raise InputError("must be numbers in rows of one length", source=source, camera=camera, key=key) from None
    if not (a.dtype.kind in "iuf" or a.dtype == object and all(
            x is None or isinstance(x, (int, float)) and not isinstance(x, bool) for x in a.flat)):
        raise InputError("must be numbers", source=source, camera=camera, key=key)
    return a.astype(np.float64)


def read_episode(path: str | Path) -> Episode:
    """Read and validate ``episode.json`` (frames are read lazily by ``Episode.frames``)."""
    path = Path(path)
    meta_path = path / "episode.json"
    if not meta_path.is_file():
        raise InputError("not an episode folder (no episode.json)", source=path)
    try:
        d = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc}", source=meta_path) from None
    if not isinstance(d, dict) or d.get("version") != 1:
        raise InputError("version must be 1", source=meta_path, key="version")
    for key in ("task", "views", "timestamps", "cameras", "outcome"):
        if key not in d:
            raise InputError("is missing", source=meta_path, key=key)
    t = _floats(d["timestamps"], key="timestamps", source=meta_path)
    if t.ndim != 1 or len(t) == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError("must be increasing finite numbers", source=meta_path, key="timestamps")
    if not isinstance(d["task"], str):           # null would become the prompt "None"
        raise InputError(f"must be the instruction text, got {json.dumps(d['task'])}", source=meta_path, key="task")
    if d["outcome"] not in OUTCOMES:
        raise InputError(f"must be one of {', '.join(OUTCOMES)}", source=meta_path, key="outcome")
    views = d["views"]
    if not isinstance(views, list) or not views or not all(isinstance(v, str) and v for v in views):
        raise InputError("must be a list of view names, at least one", source=meta_path, key="views")
    twice = first_repeated(views)
    if twice is not None:                    # one camera's frames would be read as two views
        raise InputError(f"view '{twice}' is listed twice", source=meta_path, key="views")
    if not isinstance(d["cameras"], dict):
        raise InputError("must be a mapping from view name to camera", source=meta_path, key="cameras")
    cams = {}
    for view in views:
        c = d["cameras"].get(view)
        if c is None:
            raise InputError(f"view '{view}' has no camera", source=meta_path, key="cameras")
        if not isinstance(c, dict):
            raise InputError("must be a mapping (width, height, model, K, dist, T_world_cam)", source=meta_path,
                             camera=view)
        for key in ("width", "height", "model", "K"):
            if key not in c:
                raise InputError("is missing", source=meta_path, camera=view, key=key)
        width, height = (positive_int(c[k], src=meta_path, camera=view, key=k) for k in ("width", "height"))
        K = _floats(c["K"], key="K", camera=view, source=meta_path)
        dist = _floats(c.get("dist") or [], key="dist", camera=view, source=meta_path)
        cam = camera_from_file(width=width, height=height, model=c["model"], K=K, dist=dist, src=meta_path,
                               camera=view)
        T_ = _floats(c.get("T_world_cam"), key="T_world_cam", camera=view, source=meta_path)
        if T_.shape == (4, 4):
            T_ = np.broadcast_to(T_, (len(t), 4, 4)).copy()
        if T_.shape != (len(t), 4, 4):
            raise InputError(f"must be one 4x4 or {len(t)} of them, got shape {T_.shape}", source=meta_path,
                             camera=view, key="T_world_cam")
        for k in range(len(t)):
            problem = transform_problem(T_[k])
            if problem:
                raise InputError(f"frame {k}: {problem}", source=meta_path, camera=view, key="T_world_cam")
        cams[view] = EpisodeView(view, cam, T_)
    progress = d.get("progress")
    if progress is not None:                 # null: the whole episode is unlabelled
        progress = _floats(progress, key="progress", source=meta_path)
        bad = np.flatnonzero(~((progress >= 0) & (progress <= 1))) if progress.shape == t.shape else [None]
        if len(bad):                         # NaN fails both comparisons: it is no label of a frame
            at = "" if bad[0] is None else f"frame {bad[0]} is {progress[bad[0]]}: "
            raise InputError(f"{at}must be {len(t)} numbers in [0, 1] (or null for an unlabelled episode)",
                             source=meta_path, key="progress")
    return Episode(path, d["task"], list(views), t, cams, progress, d["outcome"], d.get("joints"),
                   d.get("state") or {}, d.get("meta") or {})


def episode_to_dict(*, task: str, views: list[str], timestamps, cameras: dict, progress, outcome: str,
                    joints: dict | None = None, state: dict | None = None, meta: dict | None = None) -> dict:
    """The episode.json mapping (cameras: view -> (Camera, T_world_cam (4,4) or (T,4,4)))."""
    cams = {}
    for view, (cam, T) in cameras.items():
        cams[view] = {"width": cam.width, "height": cam.height, "model": cam.model, "K": cam.K.tolist(),
                      "dist": cam.dist.tolist(), "T_world_cam": np.asarray(T).tolist()}
    out = {"version": 1, "task": task, "views": list(views), "timestamps": list(map(float, timestamps)),
           "cameras": cams, "progress": None if progress is None else list(map(float, progress)),
           "outcome": outcome}
    if joints is not None:
        out["joints"] = joints
    if state:
        out["state"] = state
    out["meta"] = meta or {}
    return out
