"""Calibration sessions (CONTRACT.md "Calibration session"): every camera of a rig, one capture.

```
SESSION/session.yaml
SESSION/joints.csv             # robot clock: column t (s) + panda_joint1..7, any rate
SESSION/<camera>/<t>.png       # camera clock: file name = capture time in seconds
```

``load_session`` reads and checks all of it (images are not decoded: their size is read from the
header) and refuses, with one line naming the file, a missing camera folder, an image name that
is not a timestamp, a folder without images, a camera the rig lacks, a joint log without ``t``
or joint columns, and an image whose time (shifted by the clock offset) falls outside the joint
log where the joints place something (a mounted camera, or a board riding on a link).

Times: every timestamp (joint rows and image names) is parsed as decimal text and one whole
number of seconds, ``Session.t_ref_s`` (the joint log's first second), is subtracted before it
becomes float64, so Unix times (~1.7e9 s) keep sub-microsecond differences.

Clock offset: ``time_offset_s`` is the camera clock minus the robot clock (one number for all
cameras, or a mapping camera -> number); an image stamped ``t_cam`` was taken at robot time
``t_cam - offset``, where ``Session.joints_at_images`` interpolates the joints (linearly per joint,
``rigtools.logs.joints_at``). A later estimate of the offset only needs ``SessionImage.t_cam_s``
and ``joints_at``.

Intrinsics: the rig gives each camera's ``width``, ``height``, ``model``, ``K`` (and ``dist``). With
``intrinsics_optional`` (``calib rig --intrinsics calibrate``) a session camera may come without ``K``
and ``dist``: its size is then read from its images, its model is the rig's or ``opencv``, and its
rig camera holds placeholder intrinsics until the session calibrates them (``Session.without_intrinsics``
names it). A fixed camera looking at a fixed board is refused then: it sees one pose of the board, and
no intrinsics follow from one view.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import yaml

from rigtools.errors import InputError
from rigtools.io import load_yaml
from rigtools.logs import (TIMESTAMP_NAME, JointTable, absolute_time_text, first_outside_span, frame_index_hint,
                           joints_at, read_joint_log, relative_time_s)
from rigtools.rig import Rig, read_rig_file, rig_from_dict

from .targets import Target, load_target

SESSION_VERSION = 1
IMAGE_SUFFIX = ".png"


@dataclass(frozen=True)
class SessionImage:
    """One image of a session.

    Attributes:
        camera: the camera's name.
        path: the image file.
        t_cam_s: capture time in the camera's clock, relative to ``Session.t_ref_s``.
    """

    camera: str
    path: Path
    t_cam_s: float


@dataclass(frozen=True, eq=False)
class Session:
    """A loaded calibration session.

    Attributes:
        root: the session folder.
        rig: the rig (cameras with intrinsics; poses may be missing: what the session calibrates).
        target: the calibration target.
        board: ``"fixed"`` (the board stays put) or the robot link it rides on.
        cameras: the camera names with a folder, in session.yaml's order.
        joints: the joint log; ``joints.t_s`` (N,) relative to ``t_ref_s``, robot clock.
        images: camera -> its images sorted by time.
        t_ref_s: whole seconds subtracted from every timestamp of the session.
        time_offset_s: camera -> camera clock minus robot clock, seconds.
        without_intrinsics: the cameras the rig gave without ``K`` (``load_session(intrinsics_optional=True)``):
            their ``rig`` camera has the images' size and model but placeholder ``K`` and no distortion, to be
            calibrated from the session before use.
        target_file: the target's file (named by a refusal of its values), or None.
    """

    root: Path
    rig: Rig
    target: Target
    board: str
    cameras: tuple[str, ...]
    joints: JointTable
    images: dict[str, list[SessionImage]]
    t_ref_s: int
    time_offset_s: dict[str, float]
    without_intrinsics: tuple[str, ...] = ()
    target_file: Path | None = None

    @property
    def board_link(self) -> str | None:
        """The link the board rides on, or None for a fixed board."""
        return None if self.board == "fixed" else self.board

    def t_robot_s(self, camera: str) -> np.ndarray:
        """(M,) robot-clock times of ``camera``'s images (``t_cam - offset``), relative to ``t_ref_s``."""
        return np.array([im.t_cam_s for im in self.images[camera]]) - self.time_offset_s[camera]

    def joints_at_images(self, camera: str) -> np.ndarray:
        """(M, n) joint positions (``joints.joint_names``) interpolated at each image of ``camera``."""
        return joints_at(self.joints, self.t_robot_s(camera))


def _needs_joints(rig: Rig, camera: str, board: str) -> bool:
    return rig.cameras[camera].mount is not None or board != "fixed"


def session_joints(rig: Rig, cameras: tuple[str, ...] | list[str], board: str, *,
                   source: str | Path | None = None) -> tuple[list[str], np.ndarray | None]:
    """The joints a session needs: those moving a mounted camera's link or the board's link.

    Args:
        rig: the rig; its robot is loaded only when some camera is mounted or the board rides on a link.
        cameras: the session's cameras.
        board: ``"fixed"`` or the link the board rides on.
        source: the file named when the board link is not in the robot (key ``board``).

    Returns:
        (names, (n, 2) limits or None when no joint is needed), base first, each joint once.
    """
    links = [rig.cameras[c].mount for c in cameras if rig.cameras[c].mount is not None]
    if board != "fixed":
        links.append(board)
    names: list[str] = []
    limits = []
    if links:
        robot = rig.robot()
        if board != "fixed" and board not in robot.links:
            raise InputError(f"board link '{board}' is not in the robot {robot.path.name} (or 'fixed')",
                             source=source, key="board")
        for link in links:
            for name, lim in zip(robot.joint_names(link), robot.joint_limits(link)):
                if name not in names:
                    names.append(name)
                    limits.append(lim)
    return names, (np.array(limits) if limits else None)


def _offsets(time_offset_s: float | Mapping[str, float], cameras: tuple[str, ...], source: Path) -> dict[str, float]:
    if isinstance(time_offset_s, Mapping):
        missing = [c for c in cameras if c not in time_offset_s]
        if missing:
            raise InputError(f"no clock offset given for camera {', '.join(missing)}", source=source)
        out = {c: float(time_offset_s[c]) for c in cameras}
    else:
        out = {c: float(time_offset_s) for c in cameras}
    bad = [c for c, v in out.items() if not np.isfinite(v)]
    if bad:
        raise InputError(f"the clock offset of camera '{bad[0]}' is not a finite number", source=source)
    return out


def _read_session_yaml(path: Path) -> dict:
    if not path.is_file():
        raise InputError("session.yaml not found (a session folder holds session.yaml, joints.csv and one folder "
                         "per camera)", source=path)
    try:
        data = load_yaml(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"invalid YAML: {str(exc).splitlines()[0]}", source=path) from None
    if not isinstance(data, dict):
        raise InputError("must be a mapping with version, rig, target, board and cameras", source=path)
    if data.get("version") != SESSION_VERSION:
        raise InputError(f"unsupported or missing version {data.get('version')!r} (expected {SESSION_VERSION})",
                         source=path, key="version")
    for key in ("rig", "target", "board"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise InputError("is missing or not a string", source=path, key=key)
    cams = data.get("cameras")
    if not isinstance(cams, list) or not cams or not all(isinstance(c, str) and c for c in cams):
        raise InputError("must be a non-empty list of camera names", source=path, key="cameras")
    if len(set(cams)) != len(cams):
        raise InputError("lists a camera twice", source=path, key="cameras")
    return data


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return im.size
    except (UnidentifiedImageError, OSError):
        raise InputError("not a readable PNG image", source=path) from None


def _image_paths(folder: Path, camera: str) -> list[Path]:
    """The images of a camera folder, sorted by name: each named by a timestamp, at least one."""
    if not folder.is_dir():
        raise InputError(f"camera folder missing (session.yaml lists camera '{camera}')", source=folder)
    paths = []
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or path.suffix.lower() != IMAGE_SUFFIX or not path.is_file():
            continue
        if not TIMESTAMP_NAME.fullmatch(path.stem):
            raise InputError(f"image name '{path.name}' is not a timestamp in seconds (e.g. 1712345678.123456.png)",
                             source=path)
        paths.append(path)
    if not paths:
        raise InputError(f"no images named <t>{IMAGE_SUFFIX} for camera '{camera}'", source=folder)
    return paths


def _camera_images(folder: Path, camera: str, t_ref_s: int, size: tuple[int, int]) -> list[SessionImage]:
    images, seen = [], {}
    for path in _image_paths(folder, camera):
        t = relative_time_s(path.stem, t_ref_s)
        if t in seen:
            raise InputError(f"same time as {seen[t]}", source=path)
        seen[t] = path.name
        wh = _image_size(path)
        if wh != size:
            raise InputError(f"image is {wh[0]}x{wh[1]} but camera '{camera}' is {size[0]}x{size[1]}", source=path)
        images.append(SessionImage(camera, path, t))
    return sorted(images, key=lambda im: im.t_cam_s)


def one_pose_refusal(camera: str, *, source: str | Path | None) -> InputError:
    """The refusal of a fixed camera without intrinsics looking at a fixed board: every image of it shows the
    board in the same pose, one view, and a lens is not calibrated from one view of a plane."""
    return InputError(f"camera '{camera}' sees the fixed board from one pose only: its intrinsics cannot be calibrated "
                      "from this session; give them in the rig or calibrate it first with anyview calib intrinsics",
                      source=source)


def _lacks_intrinsics(entry) -> bool:
    """A rig file's camera entry without ``K`` (``left:`` alone, or a mapping without it)."""
    return entry is None or (isinstance(entry, dict) and "K" not in entry)


def session_rig(path: str | Path, cameras: tuple[str, ...] | list[str], *, board: str, intrinsics_optional: bool,
                image_size) -> tuple[Rig, tuple[str, ...]]:
    """The rig of a session, its cameras without intrinsics completed or refused.

    Args:
        path: the rig file.
        cameras: the session's cameras (another camera of the rig without ``K`` is refused as ``load_rig`` does).
        board: ``"fixed"`` or the link the board rides on.
        intrinsics_optional: accept a session camera without ``K`` and ``dist`` (``--intrinsics calibrate``).
        image_size: callable camera -> (width, height) of its images, asked only for a camera without ``K``.

    Returns:
        The rig (a camera without intrinsics: the images' size, the rig's model or ``opencv``, placeholder ``K``,
        zero distortion) and the cameras without intrinsics, in ``cameras``' order.

    Raises:
        InputError: a session camera without ``K`` unless ``intrinsics_optional``; one with ``dist`` but no
            ``K``; a fixed camera without ``K`` looking at a fixed board (``one_pose_refusal``); whatever
            ``load_rig`` refuses.
    """
    path = Path(path)
    data = read_rig_file(path)
    entries = data.get("cameras") if isinstance(data, dict) else None
    key_of = {str(k): k for k in entries} if isinstance(entries, dict) else {}   # YAML may key a camera by a number
    lacking = [c for c in cameras if c in key_of and _lacks_intrinsics(entries[key_of[c]])]
    if not lacking:
        return rig_from_dict(data, source=path), ()
    if not intrinsics_optional:
        raise InputError(f"camera '{lacking[0]}' has no intrinsics: give them, or use --intrinsics calibrate",
                         source=path)
    completed = dict(entries)
    for c in lacking:
        entry = dict(entries[key_of[c]] or {})
        if "dist" in entry:
            raise InputError(f"camera '{c}' has dist but no K: give both, or neither for --intrinsics calibrate",
                             source=path)
        if "mount" not in entry and "T_link_cam" not in entry and board == "fixed":
            raise one_pose_refusal(c, source=path)
        width, height = image_size(c)
        entry.setdefault("width", width)
        entry.setdefault("height", height)
        model = entry.setdefault("model", "opencv")
        f_px = float(max(width, height))
        # placeholders: the session's calibration replaces them before anything projects (calib.rig_calib)
        entry["K"] = [[f_px, 0.0, (width - 1) / 2], [0.0, f_px, (height - 1) / 2], [0.0, 0.0, 1.0]]
        entry["dist"] = [] if model == "pinhole" else [0.0] * 4
        completed[key_of[c]] = entry
    return rig_from_dict({**data, "cameras": completed}, source=path), tuple(lacking)


def session_inputs(root: str | Path) -> list[Path]:
    """Every file and folder a session reads: its folder (images, joints.csv, session.yaml) and the rig
    and target session.yaml names, which may lie outside it (``session-from-bag`` points at the
    user's rig): what an output must never overwrite or land in."""
    root = Path(root)
    spec = _read_session_yaml(root / "session.yaml") if (root / "session.yaml").is_file() else {}
    return [root, *(root / spec[k] for k in ("rig", "target") if isinstance(spec.get(k), str))]


def load_session(root: str | Path, *, time_offset_s: float | Mapping[str, float] = 0.0,
                 intrinsics_optional: bool = False) -> Session:
    """Read and check a calibration session folder.

    Args:
        root: the session folder.
        time_offset_s: camera clock minus robot clock, seconds: one number, or camera -> number.
        intrinsics_optional: a camera may come without ``K`` and ``dist`` (``--intrinsics calibrate``; see
            ``session_rig``).

    Returns:
        The session, every image's time relative to ``t_ref_s``.

    Raises:
        InputError: one line naming the file or folder and what is wrong (see the module docstring).
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("session folder not found", source=root)
    spec_path = root / "session.yaml"
    spec = _read_session_yaml(spec_path)
    cameras = tuple(spec["cameras"])
    board = spec["board"]
    rig, without = session_rig(root / spec["rig"], cameras, board=board, intrinsics_optional=intrinsics_optional,
                               image_size=lambda c: _image_size(_image_paths(root / c, c)[0]))
    target = load_target(root / spec["target"])
    lacking = [c for c in cameras if c not in rig.cameras]
    if lacking:
        raise InputError(f"camera '{lacking[0]}' is not in the rig {spec['rig']} (rig has: {', '.join(rig.cameras)})",
                         source=spec_path, key="cameras")
    joint_names, limits = session_joints(rig, cameras, board, source=spec_path)
    joints = read_joint_log(root / "joints.csv", joint_names=joint_names, limits=limits)
    offsets = _offsets(time_offset_s, cameras, spec_path)
    images = {}
    for c in cameras:
        cam = rig.cameras[c].camera
        images[c] = _camera_images(root / c, c, joints.t_ref_s, (cam.width, cam.height))
    session = Session(root, rig, target, board, cameras, joints, images, joints.t_ref_s, offsets, without,
                      target_file=root / spec["target"])
    lo, hi = joints.t_s[0], joints.t_s[-1]
    for c in cameras:
        if not _needs_joints(rig, c, board):
            continue
        t_robot = session.t_robot_s(c)
        k = first_outside_span(joints, t_robot)
        if k is not None:
            raise InputError(f"image time {absolute_time_text(t_robot[k] + offsets[c], joints.t_ref_s, digits=6)} s "
                             f"(robot clock {absolute_time_text(t_robot[k], joints.t_ref_s, digits=6)} s with clock "
                             f"offset {offsets[c]:+g} s) is outside joints.csv's span "
                             f"[{absolute_time_text(lo, joints.t_ref_s, digits=6)}, "
                             f"{absolute_time_text(hi, joints.t_ref_s, digits=6)}] s"
                             + frame_index_hint([im.path.name for im in images[c]]), source=images[c][k].path)
    return session
