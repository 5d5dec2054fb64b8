"""Real-robot recordings as episode folders: LeRobot v3 datasets and plain folders of frames.

Camera poses come from a rig: fixed cameras from ``T_world_cam``, mounted ones per frame from
forward kinematics of the recorded joints through ``mount`` + ``T_link_cam``. Labels are linear in
time and reach 1 at 95 % of the episode (the paper's real-robot labels); splits are 70/15/15 by
episode. The sources are only read, never modified.

LeRobot v3 layout (``codebase_version`` v3.x): ``meta/info.json`` (fps, features, ``data_path``,
``video_path`` templates), ``meta/episodes/chunk-*/file-*.parquet`` (per episode: ``length``,
``tasks``, ``dataset_from_index``/``dataset_to_index``, ``videos/<key>/chunk_index|file_index|
from_timestamp``), ``data/chunk-*/file-*.parquet`` (``episode_index``, ``frame_index``,
``timestamp``, ``observation.state``) and ``videos/<key>/chunk-*/file-*.mp4`` (episodes
concatenated; ``features[key].info`` records ``video.codec``, AV1 by default). Frames are read by
time, ``from_timestamp`` + the frame's ``timestamp``, with PyAV. v2.1 datasets are refused with
LeRobot's conversion command.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from rigtools.errors import InputError
from rigtools.io import replace_folder, write_text_atomic
from rigtools.rig import Rig, load_rig

from .clips import split_of, time_linear_progress
from .sim import write_episode_folder

REAL_SPLIT = (0.7, 0.15, 0.15)
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def _camera_poses(rig: Rig, view: str, q: np.ndarray | None, n: int, *, source) -> np.ndarray:
    """T_world_cam (4, 4) for a fixed camera, (n, 4, 4) for a mounted one (from joints q (n, 7))."""
    cam = rig.camera(view)
    if not cam.has_pose:
        raise InputError("has intrinsics but no pose: calibrate it with anyview calib handeye first",
                         source=rig.source, camera=view)
    if not cam.is_mounted:
        return rig.T_world_cam(view)
    if q is None:
        raise InputError(f"camera '{view}' is mounted on {cam.mount} but the recording has no joint states",
                         source=source)
    return rig.T_world_cam(view, q)


def _record(*, task: str, views: list[str], t_s: np.ndarray, rig: Rig, poses: dict, q: np.ndarray | None,
            full_at: float, split: str, execution: str, meta: dict) -> dict:
    from rigtools.episode import episode_to_dict

    cams = {v: (rig.camera(v).camera, poses[v]) for v in views}
    joints = None if q is None else {"names": PANDA_JOINTS, "values": np.asarray(q).tolist()}
    m = dict(meta, split=split, execution=execution, source_kind="real", label="time-linear", full_at=full_at)
    return episode_to_dict(task=task, views=views, timestamps=t_s, cameras=cams,
                           progress=time_linear_progress(len(t_s), full_at=full_at), outcome="demo", joints=joints,
                           meta=m)


def _check_out(out: Path, sources: list[Path]) -> None:
    for s in sources:
        if out.resolve() == s.resolve() or s.resolve() in out.resolve().parents:
            raise InputError("must not be inside the recording it imports", source=out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("exists and is not an empty folder; use a new --out", source=out)
    if not out.parent.is_dir():
        raise InputError("output folder's parent does not exist", source=out.parent)


@contextlib.contextmanager
def _staged(out: Path):
    """Import into a hidden folder beside ``out``; it becomes ``out`` only when the import completes."""
    tmp = out.parent / f".{out.name}.importing-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        replace_folder(tmp, out)  # an existing out was checked empty by _check_out
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _manifest(out: Path, kind: str, entries: list[dict], settings: dict) -> dict:
    manifest = {"version": 1, "kind": kind, "settings": settings, "episodes": entries}
    write_text_atomic(out / "dataset.json", json.dumps(manifest, indent=1))
    return manifest


# ---- LeRobot v3 --------------------------------------------------------------------------------

def _read_parquet(path: Path):
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).to_pydict()
    except Exception as exc:  # pyarrow raises several types for bad files
        raise InputError(f"cannot read parquet: {exc}", source=path) from None


def _concat_tables(paths: list[Path]) -> dict:
    out: dict = {}
    for p in paths:
        for k, v in _read_parquet(p).items():
            out.setdefault(k, []).extend(v)
    return out


def _state_joint_columns(info: dict, source: Path) -> tuple[list[int], str]:
    """Indices of panda_joint1..7 inside ``observation.state`` (by name, else the first seven)."""
    feat = info.get("features", {}).get("observation.state")
    if feat is None:
        raise InputError("has no observation.state feature (joint states are needed for a wrist camera)",
                         source=source, key="features")
    names = feat.get("names")
    if isinstance(names, dict):  # {"motors": [...]} in some datasets
        names = next(iter(names.values()), None)
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        idx = []
        for j in PANDA_JOINTS:
            hits = [i for i, n in enumerate(names) if n == j or n.endswith(j) or n == j.replace("panda_", "")]
            if not hits:
                break
            idx.append(hits[0])
        if len(idx) == 7:
            return idx, "by name"
    size = int(np.prod(feat.get("shape", [0])))
    if size < 7:
        raise InputError(f"observation.state has {size} values; a Panda needs 7 joint positions", source=source)
    return list(range(7)), "first seven values of observation.state"


AV1_CODECS = ("av1", "libdav1d", "libaom-av1", "libsvtav1")
V21_CONVERSION = "python -m lerobot.scripts.convert_dataset_v21_to_v30 --repo-id=REPO --root=DIR --push-to-hub=false"


def _check_video_codecs(info: dict, keys, source: Path) -> None:
    """Refuse, before any work, a video whose codec (``features[key].info["video.codec"]``, which
    LeRobot's writer records) this machine cannot decode."""
    try:
        import av
    except ImportError:
        av = None
    for key in keys:
        codec = str((info["features"][key].get("info") or {}).get("video.codec", "")).lower()
        if not codec:
            continue
        where = dict(source=source, key=f"features.{key}.info.video.codec")
        if av is None:
            if codec in AV1_CODECS:  # OpenCV's pinned FFmpeg has no AV1 decoder
                raise InputError(f"'{key}' is {codec} video: decoding it needs PyAV (pip install av)", **where)
            continue
        names = ("libdav1d", "av1", "libaom-av1") if codec in AV1_CODECS else (codec,)
        if not any(_has_decoder(av, n) for n in names):
            raise InputError(f"'{key}' is {codec} video and this PyAV build has no decoder for it (PyAV's wheels "
                             "ship libdav1d for AV1); re-encode it, e.g. to H.264", **where)


def _has_decoder(av, name: str) -> bool:
    try:
        av.codec.Codec(name, "r")
        return True
    except Exception:  # noqa: BLE001 - PyAV raises its own kinds for an unknown codec
        return False


def _video_frames(path: Path, times_s: np.ndarray, fps: float) -> np.ndarray:
    """(n, H, W, 3) uint8 RGB frames of a (concatenated) video at ``times_s`` (seconds in the file:
    the episode's ``from_timestamp`` plus its frame timestamps), each the decoded frame nearest in
    presentation time, within half a frame period (LeRobot reads frames by timestamp too).

    Decoded with PyAV (FFmpeg with libdav1d: AV1, LeRobot's default codec, H.264, ...); OpenCV
    when PyAV is not installed.
    """
    if not path.is_file():
        raise InputError("video file is missing", source=path)
    tol = 0.5 / fps
    try:
        import av
    except ImportError:
        return _video_frames_cv2(path, times_s, fps)
    try:
        container = av.open(str(path))
    except Exception as exc:  # noqa: BLE001 - FFmpeg errors come in many kinds
        raise InputError(f"cannot open the video: {str(exc).splitlines()[0]}", source=path) from None
    with container:
        stream = container.streams.video[0] if container.streams.video else None
        if stream is None:
            raise InputError("has no video stream", source=path)
        start = float(times_s.min()) - tol
        if start > 0 and stream.time_base is not None:
            container.seek(int(start / float(stream.time_base)), stream=stream, backward=True, any_frame=False)
        stamps, images = [], []
        try:
            for frame in container.decode(stream):
                if frame.pts is None:
                    continue
                t = float(frame.pts * stream.time_base)
                if t > float(times_s.max()) + tol:
                    break
                if t >= start:
                    stamps.append(t)
                    images.append(frame.to_ndarray(format="rgb24"))
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"cannot decode the {stream.codec_context.name} video: {str(exc).splitlines()[0]}",
                             source=path) from None
    if not stamps:
        raise InputError(f"has no frames from {float(times_s.min()):.3f} s (codec {stream.codec_context.name})",
                         source=path)
    stamps_a = np.asarray(stamps)
    nearest = np.abs(stamps_a[None, :] - np.asarray(times_s)[:, None]).argmin(axis=1)
    off = np.abs(stamps_a[nearest] - times_s)
    if off.max() > tol:
        k = int(off.argmax())
        raise InputError(f"has no frame within {tol * 1e3:.0f} ms of {times_s[k]:.3f} s (nearest {stamps_a[nearest[k]]:.3f}"
                         " s)", source=path)
    return np.stack([images[i] for i in nearest])


def _video_frames_cv2(path: Path, times_s: np.ndarray, fps: float) -> np.ndarray:
    """OpenCV fallback of ``_video_frames`` (frames counted from ``times_s[0]`` at ``fps``)."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError("cannot open the video (OpenCV's FFmpeg may lack this codec, e.g. AV1: pip install av)",
                         source=path)
    first = int(round(float(times_s[0]) * fps))
    idx = np.round(np.asarray(times_s) * fps).astype(int) - first
    if first:
        cap.set(cv2.CAP_PROP_POS_FRAMES, first)
    out = []
    while len(out) <= idx.max():
        ok, img = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    cap.release()
    if len(out) <= idx.max():
        raise InputError(f"has {len(out)} frames from {float(times_s[0]):.3f} s, the episode needs {idx.max() + 1}",
                         source=path)
    return np.stack([out[i] for i in idx])


def import_lerobot(dataset: str | Path, *, rig_path: str | Path, out: str | Path, camera_map: str,
                   task: str | None = None, seed: int = 0, full_at: float = 0.95, frames: int | None = None,
                   progress: bool = True) -> dict:
    """Import a LeRobot v3 dataset as episode folders (one per LeRobot episode).

    Args:
        camera_map: ``video_key=rig_camera`` pairs, comma separated.
        frames: keep this many frames per episode (uniform), or all.

    Returns:
        the manifest written to ``OUT/dataset.json``.
    """
    from tqdm import tqdm

    from .clips import uniform_indices

    root = Path(dataset)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise InputError("not a LeRobot dataset (no meta/info.json)", source=root)
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc}", source=info_path) from None
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3"):
        raise InputError(f"codebase_version {version or '?'} is not LeRobot v3; convert it with {V21_CONVERSION}",
                         source=info_path, key="codebase_version")
    rig = load_rig(rig_path)
    pairs = {}
    for item in [p for p in camera_map.split(",") if p.strip()]:
        if "=" not in item:
            raise InputError(f"'{item}' is not video_key=rig_camera", key="--cameras")
        k, v = (s.strip() for s in item.split("=", 1))
        if info.get("features", {}).get(k, {}).get("dtype") != "video":
            videos = [f for f, d in info.get("features", {}).items() if d.get("dtype") == "video"]
            raise InputError(f"'{k}' is not a video feature (videos: {', '.join(videos) or 'none'})", source=info_path,
                             key="features")
        rig.camera(v)
        pairs[k] = v
    if not pairs:
        raise InputError("needs at least one video_key=rig_camera pair", key="--cameras")
    _check_video_codecs(info, pairs, info_path)
    out = Path(out)
    _check_out(out, [root])
    fps = float(info["fps"])
    ep_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not ep_files:
        raise InputError("no meta/episodes/chunk-*/file-*.parquet", source=root)
    eps = _concat_tables(ep_files)
    tasks_text = {}
    tasks_path = root / "meta" / "tasks.parquet"
    if tasks_path.is_file():
        t = _read_parquet(tasks_path)
        for i, name in zip(t.get("task_index", []), t.get("task", t.get("__index_level_0__", []))):
            tasks_text[int(i)] = str(name)
    need_joints = any(rig.camera(v).is_mounted for v in pairs.values())
    joint_idx, joint_how = _state_joint_columns(info, info_path) if need_joints else (None, "")
    with _staged(out) as stage:
        data_cache: dict[Path, dict] = {}
        entries = []
        n_eps = len(eps["episode_index"])
        for row in tqdm(range(n_eps), desc="import lerobot", unit="ep", disable=not progress):
            ep = int(eps["episode_index"][row])
            name = f"episode-{ep:06d}"
            chunk, file = int(eps["data/chunk_index"][row]), int(eps["data/file_index"][row])
            data_path = root / info["data_path"].format(chunk_index=chunk, file_index=file)
            if data_path not in data_cache:
                if not data_path.is_file():
                    raise InputError("data file is missing", source=data_path)
                data_cache = {data_path: _read_parquet(data_path)}
            data = data_cache[data_path]
            rows = [i for i, e in enumerate(data["episode_index"]) if int(e) == ep]
            rows.sort(key=lambda i: int(data["frame_index"][i]))
            n = len(rows)
            if n == 0:
                raise InputError(f"episode {ep} has no rows", source=data_path)
            keep = np.arange(n) if not frames or frames >= n else np.unique(uniform_indices(n, frames))
            t_s = np.asarray([float(data["timestamp"][rows[i]]) for i in keep])   # from the episode's start
            q = None
            if need_joints:
                state = np.asarray([data["observation.state"][rows[i]] for i in keep], dtype=np.float64)
                q = state[:, joint_idx]
            images, poses = {}, {}
            for key, view in pairs.items():
                vchunk = int(eps[f"videos/{key}/chunk_index"][row])
                vfile = int(eps[f"videos/{key}/file_index"][row])
                start = float(eps[f"videos/{key}/from_timestamp"][row])
                vpath = root / info["video_path"].format(video_key=key, chunk_index=vchunk, file_index=vfile)
                imgs = _video_frames(vpath, start + t_s, fps)
                cam = rig.camera(view).camera
                if (imgs.shape[2], imgs.shape[1]) != (cam.width, cam.height):
                    raise InputError(f"frames are {imgs.shape[2]}x{imgs.shape[1]}, rig camera '{view}' is "
                                     f"{cam.width}x{cam.height}", source=vpath)
                images[view] = imgs
                poses[view] = _camera_poses(rig, view, q, len(keep), source=data_path)
            text = task
            if text is None:
                ep_tasks = eps.get("tasks", [None] * n_eps)[row]
                text = ep_tasks[0] if isinstance(ep_tasks, list) and ep_tasks else (ep_tasks or tasks_text.get(0, ""))
            execution = f"lerobot:{root.name}:{ep}"
            split = split_of(execution, fractions=REAL_SPLIT, seed=seed)
            record = _record(task=str(text), views=list(pairs.values()), t_s=t_s, rig=rig, poses=poses, q=q,
                             full_at=full_at, split=split, execution=execution,
                             meta={"source": str(root), "lerobot_episode": ep, "joints_from": joint_how,
                                   "frames_kept": keep.tolist(), "frames_total": n})
            write_episode_folder(stage / name, record, images)
            entries.append({"name": name, "kind": "demo", "outcome": "demo", "split": split, "execution": execution,
                            "labeled": True})
        manifest = _manifest(stage, "real", entries, {"source": str(root), "rig": str(rig_path), "cameras": pairs,
                                                      "seed": seed, "full_at": full_at, "split": list(REAL_SPLIT)})
    return manifest


# ---- plain folders ------------------------------------------------------------------------------

def import_folder(folder: str | Path, *, rig_path: str | Path, out: str | Path, task: str, seed: int = 0,
                  full_at: float = 0.95, progress: bool = True) -> dict:
    """Import ``FOLDER/<episode>/<camera>/*.png`` (+ ``joints.csv``, one row per frame, column ``t``).

    Views are the rig cameras that have a sub-folder; every view needs the same number of frames.
    A mounted camera needs ``joints.csv`` (CONTRACT.md "Robot logs").
    """
    import cv2
    from tqdm import tqdm

    from rigtools.logs import read_joint_table

    root = Path(folder)
    if not root.is_dir():
        raise InputError("is not a folder", source=root)
    rig = load_rig(rig_path)
    out = Path(out)
    _check_out(out, [root])
    episodes = sorted(p for p in root.iterdir() if p.is_dir())
    if not episodes:
        raise InputError("has no episode sub-folders", source=root)
    with _staged(out) as stage:
        entries = []
        for ep in tqdm(episodes, desc="import folder", unit="ep", disable=not progress):
            views = [v for v in rig.cameras if (ep / v).is_dir()]
            if not views:
                raise InputError(f"has no folder named like a rig camera ({', '.join(rig.cameras)})", source=ep)
            images = {}
            for v in views:
                files = sorted(p for p in (ep / v).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
                imgs = []
                for f in files:
                    img = cv2.imread(str(f), cv2.IMREAD_COLOR)
                    if img is None:
                        raise InputError("cannot read the image", source=f)
                    imgs.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
                if not imgs:
                    raise InputError("has no frames", source=ep / v)
                images[v] = np.stack(imgs)
            counts = {v: len(x) for v, x in images.items()}
            if len(set(counts.values())) != 1:
                raise InputError(f"views have different frame counts {counts}", source=ep)
            n = next(iter(counts.values()))
            q, t_s = None, None
            log_path = ep / "joints.csv"
            if log_path.is_file():
                robot = rig.robot()
                log = read_joint_table(log_path, joint_names=PANDA_JOINTS, limits=robot.joint_limits("panda_link8"))
                if len(log) != n:
                    raise InputError(f"has {len(log)} rows, the views have {n} frames", source=log_path)
                q, t_s = log.q, log.t_s
            if t_s is None:
                raise InputError("is missing (it gives the frame times and joint positions)", source=log_path)
            poses = {v: _camera_poses(rig, v, q, n, source=log_path) for v in views}
            execution = f"folder:{root.name}:{ep.name}"
            split = split_of(execution, fractions=REAL_SPLIT, seed=seed)
            record = _record(task=task, views=views, t_s=t_s, rig=rig, poses=poses, q=q, full_at=full_at, split=split,
                             execution=execution, meta={"source": str(ep)})
            write_episode_folder(stage / ep.name, record, images)
            entries.append({"name": ep.name, "kind": "demo", "outcome": "demo", "split": split, "execution": execution,
                            "labeled": True})
        manifest = _manifest(stage, "real", entries, {"source": str(root), "rig": str(rig_path), "seed": seed,
                                                      "full_at": full_at, "split": list(REAL_SPLIT)})
    return manifest
