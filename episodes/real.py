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
time, ``from_timestamp`` + the frame's ``timestamp``, with PyAV; image features (``use_videos=False``)
from the PNG bytes embedded in the data files. v2.1 datasets are refused with LeRobot's conversion
command.

Nothing is guessed: joints are read from ``observation.state`` only by name (or ``--joint-columns``),
a Cartesian state only through ``--state-format`` (the pose readers of ``calib handeye --poses``,
which refuse numbers that belie ``--units``: ``rigtools.logs.pose_units``, ``MAX_REACH_M``), else a
mounted camera is refused in one line naming the state's columns. A plain folder's views are its
sub-folders named as rig cameras, the same in every episode, or those of ``--cameras``. Each frame's task
(``task_index``) is kept in ``meta.tasks`` with its frame range; the instruction follows a stated
rule (``TASK_RULES``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from rigtools.episode import frame_files, stack_frames
from rigtools.errors import InputError, first_repeated
from rigtools.logs import POSE_COLUMNS, POSE_FORMATS, PoseFormat, pose_units, poses_from_values
from rigtools.io import (check_new_folder, decode_image, decoded_whole, read_image, staged_folder,
                         write_text_atomic)
from rigtools.rig import Rig, load_rig

from .clips import check_full_at, split_of, time_linear_progress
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
            full_at: float, split: str, execution: str, meta: dict, state: dict | None = None) -> dict:
    from rigtools.episode import episode_to_dict

    cams = {v: (rig.camera(v).camera, poses[v]) for v in views}
    joints = None if q is None else {"names": PANDA_JOINTS, "values": np.asarray(q).tolist()}
    m = dict(meta, split=split, execution=execution, source_kind="real", label="time-linear", full_at=full_at)
    return episode_to_dict(task=task, views=views, timestamps=t_s, cameras=cams,
                           progress=time_linear_progress(len(t_s), full_at=full_at), outcome="demo", joints=joints,
                           state=state, meta=m)


def _check_out(out: Path, sources: list[Path]) -> None:
    check_new_folder(out, *sources)


def _staged(out: Path):
    """Import into a hidden folder beside ``out``; it becomes ``out`` only when the import completes."""
    return staged_folder(out, tag="importing")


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


TaskRule = Literal["join", "first", "last"]
TASK_RULES: dict[str, str] = {
    "join": "the episode's tasks in frame order, joined by ', then ' (one task: that task)",
    "first": "the task of the episode's first frame",
    "last": "the task of the episode's last frame",
}
# columns of a LeRobot data file that are bookkeeping, not robot state
BOOKKEEPING = ("timestamp", "frame_index", "episode_index", "index", "task_index")
XYZQ_NAMES = ("x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass(frozen=True)
class StateSpec:
    """How ``observation.state`` places a mounted camera: joint positions by name (default) or
    by ``joint_columns``, or a link pose laid out as a ``calib handeye --poses`` format.

    Attributes:
        joint_columns: names (or 0-based positions, for a state without names) of the state
            entries holding panda_joint1..7, in that order.
        state_format: a pose layout of ``rigtools.logs.POSE_FORMATS`` (not ``tum``): the state
            holds ``T_world_<state_link>``.
        state_link: the robot link whose pose the state holds (e.g. panda_hand_tcp for
            libfranka's O_T_EE); it must be rigidly attached to the camera's mount.
        state_columns: the state entries holding the pose, in the format's order (default for
            xyzq: the entries named x, y, z, qx, qy, qz, qw).
        euler, units: as ``calib handeye --euler / --units`` (``xyzeuler`` has no default units:
            ``rigtools.logs.pose_units``).
    """

    joint_columns: tuple[str, ...] | None = None
    state_format: PoseFormat | None = None
    state_link: str | None = None
    state_columns: tuple[str, ...] | None = None
    euler: str = "xyz"
    units: str | None = None

    def __post_init__(self):
        # flags of a pose state without --state-format would be ignored: the state is then read as joints
        given = [flag for flag, v in (("--units", self.units), ("--state-link", self.state_link),
                                      ("--state-columns", self.state_columns)) if v]
        if self.state_format is None and given:
            raise InputError(f"{', '.join(given)} describe{'s' if len(given) == 1 else ''} a pose state: give "
                             "--state-format too (without it the state is read as joint positions)", key=given[0])


@dataclass(frozen=True)
class StatePlan:
    """What the importer reads from ``observation.state``: ``kind`` joints (``index`` of the
    7 joints) or pose (``index`` of the pose columns, in ``spec.state_format``'s order), or
    none (no mounted camera and no joints by name); ``how`` says which, for episode.json."""

    kind: Literal["joints", "pose", "none"]
    index: tuple[int, ...] = ()
    how: str = ""


def _state_names(info: dict) -> list[str] | None:
    """The entry names of ``observation.state`` (``names`` as a list, or ``{"motors": [...]}``)."""
    names = (info.get("features", {}).get("observation.state") or {}).get("names")
    if isinstance(names, dict):  # {"motors": [...]} in some datasets
        names = next(iter(names.values()), None)
    if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
        return names
    return None


def _state_listing(names: list[str] | None, size: int) -> str:
    return ", ".join(names) if names else f"{size} unnamed values"


def _column_indices(columns: tuple[str, ...], names: list[str] | None, size: int, *, flag: str,
                    source: Path) -> tuple[int, ...]:
    """Positions in ``observation.state`` of ``columns`` (entry names, or 0-based positions when
    the state has no names); each must name exactly one entry."""
    out = []
    for c in columns:
        if names is not None and c in names:
            if names.count(c) > 1:
                raise InputError(f"{flag}: observation.state has {names.count(c)} entries named '{c}'", source=source,
                                 key="features.observation.state.names")
            out.append(names.index(c))
        elif names is None and c.isdigit() and int(c) < size:
            out.append(int(c))
        else:
            raise InputError(f"{flag}: '{c}' is not an entry of observation.state ({_state_listing(names, size)})",
                             source=source, key="features.observation.state.names")
    return tuple(out)


def _joints_by_name(names: list[str], source: Path) -> tuple[int, ...] | None:
    """Positions of panda_joint1..7 among the state's names (``panda_joint1``, ``.../panda_joint1``
    or ``joint1``), None when any is missing; a joint matched by two entries is an error."""
    idx = []
    for j in PANDA_JOINTS:
        hits = [i for i, n in enumerate(names) if n == j or n.endswith("/" + j) or n.endswith("." + j)
                or n == j.replace("panda_", "")]
        if len(hits) > 1:
            raise InputError(f"observation.state entries {', '.join(names[i] for i in hits)} all name {j}: give "
                             "--joint-columns", source=source, key="features.observation.state.names")
        if not hits:
            return None
        idx.append(hits[0])
    return tuple(idx)


def resolve_state(info: dict, source: Path, *, spec: StateSpec, mounted: list[str]) -> StatePlan:
    """Decide, from ``meta/info.json`` alone, how ``observation.state`` is read; never by position.

    Args:
        info: the dataset's info.json.
        source: its path (for messages).
        spec: the user's choice (``--joint-columns`` / ``--state-format``), or the default
            (joints by name).
        mounted: the rig cameras to import that ride on a link (they need the state).

    Raises:
        InputError: one line naming the state's columns when the joints (or the pose) cannot be
            found by name, are ambiguous, or the state is missing while a camera needs it.
    """
    feat = info.get("features", {}).get("observation.state")
    if feat is None:
        if mounted or spec.joint_columns or spec.state_format:
            raise InputError(f"has no observation.state feature (camera {', '.join(mounted) or '?'} rides on the "
                             "robot: its pose needs the robot's state)", source=source, key="features")
        return StatePlan("none")
    names = _state_names(info)
    size = int(np.prod(feat.get("shape", [0])))
    if spec.state_format is not None:
        if spec.joint_columns:
            raise InputError("give --joint-columns or --state-format, not both", key="--state-format")
        if spec.state_format not in POSE_FORMATS or spec.state_format == "tum":
            raise InputError(f"'{spec.state_format}' is not a row pose format (use one of "
                             f"{', '.join(f for f in POSE_FORMATS if f != 'tum')})", key="--state-format")
        if not spec.state_link:
            raise InputError("--state-format needs --state-link LINK: the robot link whose pose the state holds (e.g. "
                             "panda_hand_tcp for libfranka's O_T_EE)", key="--state-link")
        pose_units(spec.state_format, spec.units, format_flag="--state-format")     # before any frame is read
        columns = spec.state_columns or (XYZQ_NAMES if spec.state_format == "xyzq" else None)
        width = {"xyzq": 7, **POSE_COLUMNS}[spec.state_format]
        if columns is None or len(columns) != width:
            raise InputError(f"--state-format {spec.state_format} needs --state-columns with {width} entries of "
                             f"observation.state in the format's order (it has: {_state_listing(names, size)})",
                             source=source, key="--state-columns")
        idx = _column_indices(tuple(columns), names, size, flag="--state-columns", source=source)
        return StatePlan("pose", idx, f"observation.state {','.join(columns)} as T_world_{spec.state_link} "
                                      f"({spec.state_format})")
    if spec.joint_columns:
        if len(spec.joint_columns) != len(PANDA_JOINTS):
            raise InputError(f"--joint-columns needs {len(PANDA_JOINTS)} entries ({', '.join(PANDA_JOINTS)} in order), "
                             f"got {len(spec.joint_columns)}", key="--joint-columns")
        idx = _column_indices(spec.joint_columns, names, size, flag="--joint-columns", source=source)
        return StatePlan("joints", idx, f"observation.state {','.join(spec.joint_columns)} (--joint-columns)")
    idx = _joints_by_name(names, source) if names else None
    if idx is not None:
        return StatePlan("joints", idx, "observation.state by name")
    if mounted:
        raise InputError(f"observation.state ({_state_listing(names, size)}) does not name the joints "
                         f"{PANDA_JOINTS[0]}..{PANDA_JOINTS[-1]} that place camera {', '.join(mounted)}: name them "
                         "with "
                         "--joint-columns, or read a link pose with --state-format xyzq --state-link LINK",
                         source=source, key="features.observation.state.names")
    return StatePlan("none")


def _T_link_mount(rig: Rig, link: str, mount: str) -> np.ndarray:
    """(4, 4) fixed transform from the state's link to a camera mount rigidly attached to it."""
    if link == mount:
        return np.eye(4)
    robot = rig.robot()
    for name in (link, mount):
        if name not in robot.links:
            raise InputError(f"--state-link {link}: link '{name}' is not in the robot {robot.path.name}",
                             source=rig.source, key="--state-link")
    if robot.joint_names(link) != robot.joint_names(mount):
        moving = sorted(set(robot.joint_names(link)) ^ set(robot.joint_names(mount)))
        raise InputError(f"--state-link {link} and the camera mount {mount} move apart (joints {', '.join(moving)} "
                         "between them): the state's pose cannot place the camera", source=rig.source,
                         key="--state-link")
    q0 = np.zeros(len(robot.joint_names(mount)))
    return np.linalg.inv(robot.fk(q0, link)) @ robot.fk(q0, mount)


def task_runs(task_index: list[int], texts: dict[int, str], *, source: Path) -> list[dict]:
    """Consecutive frames with one task: ``[{"task", "frames": [first, end)}]`` in frame order.

    Args:
        task_index: (n,) the ``task_index`` of each frame of an episode, in frame order.
        texts: task_index -> instruction (``meta/tasks.parquet``).
    """
    runs: list[dict] = []
    for k, ti in enumerate(task_index):
        if int(ti) not in texts:
            raise InputError(f"frame {k}: task_index {int(ti)} is not in meta/tasks.parquet", source=source,
                             key="task_index")
        if runs and runs[-1]["task_index"] == int(ti):
            runs[-1]["frames"][1] = k + 1
        else:
            runs.append({"task": texts[int(ti)], "task_index": int(ti), "frames": [k, k + 1]})
    return runs


def instruction(runs: list[dict], rule: TaskRule) -> str:
    """The instruction the model sees, by ``rule`` (``TASK_RULES``)."""
    if rule == "first":
        return runs[0]["task"]
    if rule == "last":
        return runs[-1]["task"]
    texts = [r["task"] for r in runs]
    return ", then ".join(t for k, t in enumerate(texts) if k == 0 or t != texts[k - 1])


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


def _image_frames(cells: list, *, root: Path, source: Path, key: str) -> list[np.ndarray]:
    """n (H, W, 3) uint8 RGB frames of an image feature (``use_videos=False``): each cell is
    LeRobot's (Hugging Face ``datasets``) image struct ``{"bytes": PNG/JPEG bytes, "path": ...}``,
    the bytes embedded in the data file, else a file relative to the dataset root."""
    import cv2

    out = []
    for k, cell in enumerate(cells):
        data = cell.get("bytes") if isinstance(cell, dict) else cell
        if data is None and isinstance(cell, dict) and cell.get("path"):
            f = root / cell["path"]
            if not f.is_file():
                raise InputError(f"frame {k}: '{key}' names {cell['path']}, which is missing", source=source)
            data = f.read_bytes()
        img, said = (None, "") if not data else decode_image(data, cv2.IMREAD_COLOR)
        if not decoded_whole(img, said):
            raise InputError(f"frame {k}: '{key}' holds no decodable image", source=source, key=key)
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return out                      # stacked by the caller, once each is checked to be the camera's size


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


def _joint_limits(rig: Rig) -> np.ndarray | None:
    """(7, 2) limits of the joints the importer reads (``PANDA_JOINTS``, in order) in the rig robot's
    URDF, or None for a robot known only by link names (no URDF): recorded joint positions far outside
    them are refused (radians read as degrees). Looked up by name, not along a chain to a link the
    rig's URDF may not have.

    Raises:
        InputError: the rig's URDF lacks one of the joints (its positions could not place a camera).
    """
    if not rig.has_kinematics:
        return None
    robot = rig.robot()
    missing = [j for j in PANDA_JOINTS if j not in robot.joints]
    if missing:
        raise InputError(f"the rig's robot URDF has no joint {', '.join(missing)}: the importer reads the arm's joints "
                         f"as {PANDA_JOINTS[0]}..{PANDA_JOINTS[-1]}", source=rig.source)
    return np.array([[robot.joints[j].lower, robot.joints[j].upper] for j in PANDA_JOINTS])


def _checked_rows(data: dict, rows: list[int], *, plan: StatePlan, info: dict, limits: np.ndarray | None, ep: int,
                  source: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """An episode's timestamps (n,) and the state entries of ``plan`` (n, k), or None, checked as a
    joint log is (``rigtools.logs.check_joint_rows``): a NaN, a time that does not increase or a joint
    outside its limits would be written into an episode that cannot be read."""
    from rigtools.logs import check_joint_rows

    frame = np.asarray([data["frame_index"][i] for i in rows])
    t_s = np.asarray([data["timestamp"][i] for i in rows], dtype=np.float64)
    values = None
    if plan.kind != "none":
        width = int(np.prod(info["features"]["observation.state"].get("shape", [0])))
        cells = [data["observation.state"][i] for i in rows]
        short = next((k for k, c in enumerate(cells) if c is None or np.size(c) != width), None)
        if short is not None:
            raise InputError(f"episode {ep}, frame {frame[short]}, column observation.state: "
                             f"{0 if cells[short] is None else np.size(cells[short])} values, info.json declares "
                             f"{width}", source=source)
        values = np.asarray(cells, dtype=np.float64).reshape(len(rows), width)[:, list(plan.index)]
    q, columns = np.empty((len(rows), 0)), []        # a pose state's numbers are checked by poses_from_values
    if plan.kind == "joints":
        names = _state_names(info)
        q, columns = values, [f"observation.state[{names[i] if names else i}]" for i in plan.index]
    check_joint_rows(q, joint_names=columns, rows=frame, t_s=t_s, time_column="timestamp", limits=limits,
                     row_word=f"episode {ep}, frame", source=source)
    return t_s, values


def _per_frame_state(info: dict, data: dict, rows: list[int]) -> tuple[dict, dict]:
    """Every numeric per-frame feature of the data file but the bookkeeping columns
    (``observation.state`` with its gripper, ``action``, ...): ``{key: T x n}`` and their entry
    names ``{key: [...]}`` where info.json has them."""
    state, names = {}, {}
    for key, feat in info.get("features", {}).items():
        if key in BOOKKEEPING or key not in data or feat.get("dtype") in ("video", "image", "string"):
            continue
        values = np.asarray([data[key][i] for i in rows], dtype=np.float64)
        state[key] = values.reshape(len(rows), -1).tolist()          # (T, n)
        n = feat.get("names")
        n = next(iter(n.values()), None) if isinstance(n, dict) else n
        if isinstance(n, list):
            names[key] = n
    return state, names


def _episode_tasks(*, data: dict, rows: list[int], listed, texts: dict[int, str], ep: int, source: Path,
                   override: str | None) -> list[dict]:
    """The episode's tasks with their frame ranges (``task_runs``), from the per-frame
    ``task_index``; without it, the one task the episode lists (several cannot be ordered)."""
    if "task_index" in data:
        runs = task_runs([int(data["task_index"][i]) for i in rows], texts, source=source)
    else:
        listed = [str(t) for t in (listed if isinstance(listed, list) else [listed] if listed else [])]
        if len(listed) > 1 and override is None:
            raise InputError(f"episode {ep} lists {len(listed)} tasks ({'; '.join(listed)}) but the data has no "
                             "task_index column to order them: give --task", source=source, key="task_index")
        text = listed[0] if listed else texts.get(0, override or "")
        runs = [{"task": text, "task_index": None, "frames": [0, len(rows)]}]
    return [{"task": r["task"], "frames": r["frames"]} for r in runs]


def _check_info(info: dict, source: Path) -> float:
    """The frame rate of a LeRobot info.json, once its ``features`` are known to be a mapping of
    mappings and ``fps`` a positive number (the rest of the import reads them without a second look)."""
    features = info.get("features")
    if not isinstance(features, dict) or not all(isinstance(f, dict) for f in features.values()):
        raise InputError("must be a mapping from feature name to its dtype, shape and names", source=source,
                         key="features")
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (np.isfinite(fps) and fps > 0):
        raise InputError(f"must be the frames per second, a positive number, got {fps!r}", source=source, key="fps")
    return float(fps)


def _path_of(info: dict, key: str, source: Path, **fields) -> str:
    """A file of the dataset by its info.json template (``data_path``, ``video_path``)."""
    template = info.get(key)
    try:
        if not isinstance(template, str):
            raise TypeError
        return template.format(**fields)
    except (TypeError, KeyError, IndexError, ValueError):
        raise InputError(f"must be a path template with {', '.join('{' + f + '}' for f in fields)}, got "
                         f"{template!r}", source=source, key=key) from None


def _require_columns(table: dict, names: list[str], *, source: Path) -> None:
    missing = [c for c in names if c not in table]
    if missing:
        raise InputError(f"has no column {', '.join(missing)} (columns: {', '.join(table) or 'none'})", source=source)


def _camera_pairs(text: str, rig: Rig, *, source_word: str, check_source=None, bare: bool = False) -> dict[str, str]:
    """``--cameras`` of an import: ``source=rig_camera`` items, comma separated, as source -> rig camera.

    Args:
        text: the flag's value; rig: the rig whose cameras are named.
        source_word: what a source is (``video_key``, ``folder``), for messages.
        check_source: called with each source, raises when it is not one.
        bare: whether ``camera`` alone stands for ``camera=camera``.

    Raises:
        InputError: an item without ``=`` (unless ``bare``), an unknown camera, a source or rig
            camera given twice, no item.
    """
    pairs: dict[str, str] = {}
    for item in [p.strip() for p in text.split(",") if p.strip()]:
        if "=" not in item and not bare:
            raise InputError(f"'{item}' is not {source_word}=rig_camera", key="--cameras")
        k, v = (s.strip() for s in item.split("=", 1)) if "=" in item else (item, item)
        if check_source is not None:
            check_source(k)
        rig.camera(v)
        # one source read twice, or two into one rig camera, would lose a stream without a word
        if k in pairs:
            raise InputError(f"{source_word} '{k}' is given twice", key="--cameras")
        if v in pairs.values():
            raise InputError(f"rig camera '{v}' is given twice", key="--cameras")
        pairs[k] = v
    if not pairs:
        raise InputError(f"needs at least one {source_word}=rig_camera pair", key="--cameras")
    return pairs


def import_lerobot(dataset: str | Path, *, rig_path: str | Path, out: str | Path, camera_map: str,
                   task: str | None = None, task_rule: TaskRule = "join", state: StateSpec = StateSpec(),
                   seed: int = 0, full_at: float = 0.95, frames: int | None = None, progress: bool = True) -> dict:
    """Import a LeRobot v3 dataset as episode folders (one per LeRobot episode).

    Args:
        camera_map: ``key=rig_camera`` pairs, comma separated; a key is a video feature or an
            image feature (``use_videos=False``: frames stored in the data files).
        task: the instruction for every episode (default: by ``task_rule`` from the episode's
            per-frame tasks, which episode.json keeps in ``meta.tasks`` with their frame ranges).
        state: how ``observation.state`` places mounted cameras (``StateSpec``); never by position.
        frames: keep this many frames per episode (uniform), or all.

    Returns:
        the manifest written to ``OUT/dataset.json``.

    Every numeric per-frame feature (``observation.state`` with the gripper, ``action``, ...) is
    kept under episode.json ``state`` (T x n each, entry names in ``meta.state_names``).
    """
    from tqdm import tqdm

    from .clips import uniform_indices

    check_full_at(full_at)          # before anything is read
    root = Path(dataset)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise InputError("not a LeRobot dataset (no meta/info.json)", source=root)
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc}", source=info_path) from None
    if not isinstance(info, dict):
        raise InputError("must be a mapping (LeRobot's info.json)", source=info_path)
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3"):
        raise InputError(f"codebase_version {version or '?'} is not LeRobot v3; convert it with {V21_CONVERSION}",
                         source=info_path, key="codebase_version")
    if task_rule not in TASK_RULES:
        raise InputError(f"'{task_rule}' is not a task rule ({', '.join(TASK_RULES)})", key="--task-rule")
    fps = _check_info(info, info_path)
    rig = load_rig(rig_path)
    features = info["features"]

    def check_key(k: str) -> None:
        if features.get(k, {}).get("dtype") not in ("video", "image"):
            videos = [f for f, d in features.items() if d.get("dtype") in ("video", "image")]
            raise InputError(f"'{k}' is not a video or image feature (cameras: {', '.join(videos) or 'none'})",
                             source=info_path, key="features")
    pairs = _camera_pairs(camera_map, rig, source_word="video_key", check_source=check_key)
    videos = [k for k in pairs if features[k]["dtype"] == "video"]
    _check_video_codecs(info, videos, info_path)
    mounted = [v for v in pairs.values() if rig.camera(v).is_mounted]
    plan = resolve_state(info, info_path, spec=state, mounted=mounted)
    T_link_mount = ({v: _T_link_mount(rig, state.state_link, rig.camera(v).mount) for v in mounted}
                    if plan.kind == "pose" else {})
    limits = _joint_limits(rig) if plan.kind == "joints" else None
    out = Path(out)
    _check_out(out, [root])
    ep_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not ep_files:
        raise InputError("no meta/episodes/chunk-*/file-*.parquet", source=root)
    eps = _concat_tables(ep_files)
    _require_columns(eps, ["episode_index", "data/chunk_index", "data/file_index"]
                     + [f"videos/{k}/{c}" for k in videos for c in ("chunk_index", "file_index", "from_timestamp")],
                     source=root / "meta" / "episodes")
    twice = first_repeated(int(e) for e in eps.get("episode_index", []))
    if twice is not None:                     # it would be imported twice, as one execution split two ways
        raise InputError(f"episode {twice} listed twice", source=root / "meta" / "episodes", key="episode_index")
    tasks_text = {}
    tasks_path = root / "meta" / "tasks.parquet"
    if tasks_path.is_file():
        t = _read_parquet(tasks_path)
        for i, name in zip(t.get("task_index", []), t.get("task", t.get("__index_level_0__", []))):
            tasks_text[int(i)] = str(name)
    with _staged(out) as stage:
        data_cache: dict[Path, dict] = {}
        entries = []
        n_eps = len(eps["episode_index"])
        for row in tqdm(range(n_eps), desc="import lerobot", unit="ep", disable=not progress):
            ep = int(eps["episode_index"][row])
            name = f"episode-{ep:06d}"
            chunk, file = int(eps["data/chunk_index"][row]), int(eps["data/file_index"][row])
            data_path = root / _path_of(info, "data_path", info_path, chunk_index=chunk, file_index=file)
            if data_path not in data_cache:
                if not data_path.is_file():
                    raise InputError("data file is missing", source=data_path)
                data_cache = {data_path: _read_parquet(data_path)}
                _require_columns(data_cache[data_path], ["episode_index", "frame_index", "timestamp"]
                                 + (["observation.state"] if plan.kind != "none" else [])
                                 + [k for k in pairs if k not in videos], source=data_path)
            data = data_cache[data_path]
            rows = [i for i, e in enumerate(data["episode_index"]) if int(e) == ep]
            rows.sort(key=lambda i: int(data["frame_index"][i]))
            n = len(rows)
            if n == 0:
                raise InputError(f"episode {ep} has no rows", source=data_path)
            keep = np.arange(n) if not frames or frames >= n else np.unique(uniform_indices(n, frames))
            kept_rows = [rows[i] for i in keep]
            t_all, state_all = _checked_rows(data, rows, plan=plan, info=info, limits=limits, ep=ep, source=data_path)
            t_s = t_all[keep]                                                  # from the episode's start
            q = T_world_link = None
            if plan.kind != "none":
                values = state_all[keep]
                if plan.kind == "joints":
                    q = values
                else:
                    T_world_link = poses_from_values(values, fmt=state.state_format, euler=state.euler,
                                                     units=state.units, path=data_path, lines=keep,
                                                     row_word=f"episode {ep}, frame", column="observation.state",
                                                     link=state.state_link, format_flag="--state-format")
            images, poses = {}, {}
            for key, view in pairs.items():
                if key in videos:
                    vchunk = int(eps[f"videos/{key}/chunk_index"][row])
                    vfile = int(eps[f"videos/{key}/file_index"][row])
                    start = float(eps[f"videos/{key}/from_timestamp"][row])
                    vpath = root / _path_of(info, "video_path", info_path, video_key=key, chunk_index=vchunk,
                                            file_index=vfile)
                    imgs = _video_frames(vpath, start + t_s, fps)
                else:
                    vpath = data_path
                    imgs = _image_frames([data[key][i] for i in kept_rows], root=root, source=data_path, key=key)
                images[view] = stack_frames(imgs, rig.camera(view).camera, view=view, source=vpath,
                                            what=f"rig camera '{view}'")
                if T_world_link is not None and view in T_link_mount:
                    poses[view] = T_world_link @ T_link_mount[view] @ rig.camera(view).T_link_cam
                else:
                    poses[view] = _camera_poses(rig, view, q, len(keep), source=data_path)
            runs = _episode_tasks(data=data, rows=rows, listed=eps.get("tasks", [None] * n_eps)[row],
                                  texts=tasks_text, ep=ep, source=data_path, override=task)
            text = task if task is not None else instruction(runs, task_rule)
            extra, state_names = _per_frame_state(info, data, kept_rows)
            from_index = int(eps.get("dataset_from_index", [0] * n_eps)[row])   # the frames' global "index"
            lerobot_index = ([int(data["index"][i]) for i in kept_rows] if "index" in data
                             else [from_index + int(k) for k in keep])
            execution = f"lerobot:{root.name}:{ep}"
            split = split_of(execution, fractions=REAL_SPLIT, seed=seed)
            record = _record(task=str(text), views=list(pairs.values()), t_s=t_s, rig=rig, poses=poses, q=q,
                             full_at=full_at, split=split, execution=execution, state=extra,
                             meta={"source": str(root), "lerobot_episode": ep, "lerobot_index": lerobot_index,
                                   "state_from": plan.how,
                                   "tasks": runs, "task_rule": "--task" if task is not None else task_rule,
                                   "state_names": state_names, "frames_kept": keep.tolist(), "frames_total": n})
            write_episode_folder(stage / name, record, images)
            entries.append({"name": name, "kind": "demo", "outcome": "demo", "split": split, "execution": execution,
                            "labeled": True})
        manifest = _manifest(stage, "real", entries, {"source": str(root), "rig": str(rig_path), "cameras": pairs,
                                                      "seed": seed, "full_at": full_at, "split": list(REAL_SPLIT),
                                                      "state_from": plan.how, "task_rule": task_rule})
    return manifest


# ---- plain folders ------------------------------------------------------------------------------

def _holds_images(folder: Path) -> bool:
    from rigtools.episode import FRAME_SUFFIXES

    return any(p.suffix.lower() in FRAME_SUFFIXES and not p.name.startswith(".") for p in folder.iterdir())


def _view_folders(episodes: list[Path], rig: Rig, cameras: str | None) -> dict[str, str]:
    """Sub-folder -> the rig camera whose frames it holds, the same in every episode, decided before any
    frame is read: the ``--cameras`` given (each in every episode, other folders ignored), else every
    sub-folder that holds images, each named as a rig camera (``Wrist`` beside a camera ``wrist`` would
    otherwise be dropped in silence) and the same set in every episode.

    Raises:
        InputError: naming the episode or folder and the ``--cameras`` value that resolves it.
    """
    if cameras is not None:
        pairs = _camera_pairs(cameras, rig, source_word="folder", bare=True)
        for ep in episodes:
            lacking = next((f for f in pairs if not (ep / f).is_dir()), None)
            if lacking is not None:
                raise InputError(f"has no folder '{lacking}' for camera '{pairs[lacking]}' (--cameras: every episode "
                                 "needs each)", source=ep)
        return pairs
    views = {}
    for ep in episodes:
        views[ep] = [v for v in rig.cameras if (ep / v).is_dir()]
        for d in sorted(d for d in ep.iterdir() if d.is_dir() and not d.name.startswith(".")):
            if d.name in rig.cameras or not _holds_images(d):
                continue
            same = next((c for c in rig.cameras if c.lower() == d.name.lower()), None)
            if same is not None:
                raise InputError(f"holds images but no rig camera is named '{d.name}' (rig cameras: "
                                 f"{', '.join(rig.cameras)}; '{same}' differs only in case): give --cameras "
                                 f"{','.join([v for v in views[ep] if v != same] + [f'{d.name}={same}'])} to read it "
                                 f"as camera '{same}'", source=d)
            raise InputError(f"holds images but no rig camera is named '{d.name}' (rig cameras: "
                             f"{', '.join(rig.cameras)}): give --cameras {','.join(views[ep]) or 'CAMERA,...'} to "
                             "import only those (other folders ignored), or --cameras FOLDER=CAMERA to read it as a "
                             "rig camera", source=d)
        if not views[ep]:
            raise InputError(f"has no folder named like a rig camera ({', '.join(rig.cameras)})", source=ep)
    first = episodes[0]
    odd = next((ep for ep in episodes if views[ep] != views[first]), None)
    if odd is not None:
        # the same views in every episode: a camera missing from one is an export to finish, not a dataset
        common = [v for v in views[first] if all(v in views[ep] for ep in episodes)]
        fix = (f"give --cameras {','.join(common)} to import the views every episode has" if common else
               "no view is in every episode")
        raise InputError(f"has views {', '.join(views[odd])}, episode {first.name} has {', '.join(views[first])}: "
                         f"{fix}", source=odd)
    return {v: v for v in views[first]}


def import_folder(folder: str | Path, *, rig_path: str | Path, out: str | Path, task: str, seed: int = 0,
                  full_at: float = 0.95, cameras: str | None = None, progress: bool = True) -> dict:
    """Import ``FOLDER/<episode>/<camera>/*.png`` (+ ``joints.csv``, one row per frame, column ``t``).

    Views are the rig cameras that have a sub-folder, the same in every episode, and every
    sub-folder holding images must name one; or, with ``cameras`` (``camera`` or
    ``folder=camera`` items, comma separated), just those, each in every episode. Every view of an
    episode needs the same number of frames. A mounted camera needs ``joints.csv`` (CONTRACT.md
    "Robot logs"; its ``t`` in seconds, ``rigtools.logs.check_seconds``).
    """
    import cv2
    from tqdm import tqdm

    from rigtools.logs import read_joint_table

    check_full_at(full_at)
    root = Path(folder)
    if not root.is_dir():
        raise InputError("is not a folder", source=root)
    rig = load_rig(rig_path)
    out = Path(out)
    _check_out(out, [root])
    episodes = sorted(p for p in root.iterdir() if p.is_dir())
    if not episodes:
        raise InputError("has no episode sub-folders", source=root)
    folders = _view_folders(episodes, rig, cameras)
    views = list(folders.values())
    with _staged(out) as stage:
        entries = []
        for ep in tqdm(episodes, desc="import folder", unit="ep", disable=not progress):
            images = {}
            for name, v in folders.items():
                where = ep / name
                files = frame_files(where)
                imgs = [cv2.cvtColor(read_image(f, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for f in files]
                if not imgs:
                    raise InputError("has no frames", source=where)
                images[v] = stack_frames(imgs, rig.camera(v).camera, view=v, source=where,
                                         names=[f.name for f in files], what=f"rig camera '{v}'")
            counts = {v: len(x) for v, x in images.items()}
            if len(set(counts.values())) != 1:
                raise InputError(f"views have different frame counts {counts}", source=ep)
            n = next(iter(counts.values()))
            q, t_s = None, None
            log_path = ep / "joints.csv"
            if log_path.is_file():
                log = read_joint_table(log_path, joint_names=PANDA_JOINTS, limits=_joint_limits(rig))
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
        manifest = _manifest(stage, "real", entries, {"source": str(root), "rig": str(rig_path), "cameras": folders,
                                                      "seed": seed, "full_at": full_at, "split": list(REAL_SPLIT)})
    return manifest
