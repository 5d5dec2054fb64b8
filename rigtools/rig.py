"""Rig files (CONTRACT.md "Rig file"): cameras with intrinsics and where they are.

A camera is either fixed (``T_world_cam``) or mounted on a robot link (``mount`` + ``T_link_cam``),
in which case its pose at joint positions q is ``T_world_cam = FK(q, mount) @ T_link_cam``. A camera
with neither has intrinsics only (calibrated by ``calib intrinsics``, not yet by ``calib handeye``);
a camera with ``mount`` but no ``T_link_cam`` yet is a wrist camera waiting for its hand-eye
calibration (a calibration session's rig, CONTRACT.md "Calibration session"). Anything that needs
the pose of either fails with a message saying so.
``world`` is the robot base frame. Unknown keys inside a camera's ``calibration`` mapping are
kept verbatim; readers ignore keys they do not know.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .camera import Camera
from .errors import InputError
from .io import load_yaml, write_text_atomic
from .robot import BUILTIN_PREFIX, BUILTIN_URDFS, OffsetRobot, Robot, load_robot
from .se3 import compose, transform_problem

RIG_VERSION = 1
# what an export takes as a camera name: it becomes a file name, a ROS topic and a COLMAP image name
SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


def check_camera_name(name: str, *, source=None, key: str | None = None) -> None:
    """Refuse a camera name that cannot be one folder's name: it names the view folders of
    ``data sim``, a session's image folder and report folders, so "../x" wrote outside the output
    (a separator, a leading '.', an empty or unprintable name). Exports are stricter (``SAFE_NAME``)."""
    if not name or not name.isprintable() or "/" in name or "\\" in name or name.startswith("."):
        raise InputError("a camera name must be one folder name: no '/' or '\\', not empty, not starting with '.'",
                         source=source, camera=name, key=key)
DEFAULT_ROBOT = "builtin:franka_panda"


@dataclass(frozen=True, eq=False)
class RigCamera:
    """One camera of a rig.

    Attributes:
        name: camera name (the key under ``cameras``).
        camera: intrinsic model.
        T_world_cam: (4, 4) for a fixed camera, else None.
        mount: robot link the camera moves with, else None.
        T_link_cam: (4, 4) for a mounted camera, else None (also for a camera with ``mount`` whose
            hand-eye calibration is still to come: ``is_mounted`` and ``has_pose`` are then False).
        calibration: free mapping describing what produced this camera (kept verbatim).
    """

    name: str
    camera: Camera
    T_world_cam: np.ndarray | None = None
    mount: str | None = None
    T_link_cam: np.ndarray | None = None
    calibration: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        fixed = self.T_world_cam is not None
        mounted = self.mount is not None or self.T_link_cam is not None
        if fixed and mounted:
            raise ValueError(f"camera '{self.name}' has both T_world_cam and mount + T_link_cam")
        if self.T_link_cam is not None and self.mount is None:
            raise ValueError(f"camera '{self.name}': T_link_cam needs the mount link it is relative to")
        for key in ("T_world_cam", "T_link_cam"):
            T = getattr(self, key)
            if T is not None:
                T = np.array(T, dtype=np.float64)
                T.setflags(write=False)
                object.__setattr__(self, key, T)

    @property
    def is_mounted(self) -> bool:
        """True for a camera placed by ``mount`` + ``T_link_cam``."""
        return self.mount is not None and self.T_link_cam is not None

    @property
    def has_pose(self) -> bool:
        """False for a camera with intrinsics only (not yet hand-eye calibrated), and for one with a
        ``mount`` but no ``T_link_cam`` yet."""
        return self.T_world_cam is not None or self.T_link_cam is not None

    @property
    def T_parent_cam(self) -> np.ndarray:
        """The stored pose: ``T_link_cam`` for a mounted camera, ``T_world_cam`` for a fixed one."""
        if not self.has_pose:
            raise ValueError(f"camera '{self.name}' has intrinsics but no pose yet (run anyview calib handeye)")
        return self.T_link_cam if self.is_mounted else self.T_world_cam

    def with_pose(self, T_parent_cam: np.ndarray) -> "RigCamera":
        """A copy with the stored pose replaced or set (``T_link_cam`` when the camera has a mount)."""
        key = "T_link_cam" if self.mount is not None else "T_world_cam"
        return replace(self, **{key: T_parent_cam})


@dataclass(frozen=True, eq=False)
class Rig:
    """Cameras and (optionally) the robot they are mounted on.

    Attributes:
        cameras: ordered mapping name -> RigCamera.
        urdf: ``builtin:NAME`` or an absolute URDF path; None when the file names no robot (the
            builtin Franka Panda is then used for mounted cameras).
        source: the file this rig was read from, if any (for messages).
        links: for a robot known only by the links whose poses were logged (``robot: {links:
            [...]}``, no URDF: a hand-eye calibration from a pose log), those link names; else None.
        joint_offsets_rad: joint name -> constant offset its FK adds to the logged joint (``robot:
            {joint_offsets_rad: {...}}``: what a hand-eye calibration found the arm's joints off by,
            ``calib.handeye.KINEMATIC``); None: the nominal kinematics.
        origin_offsets_m: joint name -> (3,) translation its origin is moved by (``robot:
            {origin_offsets_m: {...}}``, m, the origin's parent frame: the arm's link errors a hand-eye
            calibration with the link origins freed found); None: the nominal origins.
    """

    cameras: dict[str, RigCamera]
    urdf: str | None = None
    source: Path | None = None
    links: tuple[str, ...] | None = None
    joint_offsets_rad: dict[str, float] | None = None
    origin_offsets_m: dict[str, tuple[float, float, float]] | None = None

    def camera(self, name: str) -> RigCamera:
        """The named camera, or an InputError listing the rig's cameras."""
        if name not in self.cameras:
            raise InputError(f"no camera '{name}' (rig has: {', '.join(self.cameras) or 'none'})",
                             source=self.source)
        return self.cameras[name]

    @property
    def has_kinematics(self) -> bool:
        """Whether the rig's robot has a URDF (builtin or a file), not only link names from a pose log."""
        return not (self.urdf is None and self.links is not None)

    def robot(self) -> Robot:
        """The robot of this rig (loaded once and cached).

        Raises:
            InputError: the rig's robot has no URDF (poses only), so no kinematics.
        """
        if not self.has_kinematics:
            raise InputError(f"the rig's robot is known only by its link names ({', '.join(self.links)}; calibrated "
                             "from a pose log, no URDF): joint positions cannot place its cameras; give poses, or add "
                             "robot: {urdf: PATH}", source=self.source)
        robot = load_robot(self.urdf or DEFAULT_ROBOT)
        if self.joint_offsets_rad or self.origin_offsets_m:
            return OffsetRobot(robot, self.joint_offsets_rad, self.origin_offsets_m)
        return robot

    def joint_names(self, name: str) -> list[str]:
        """Joint columns needed to place camera ``name`` (empty for a fixed camera)."""
        cam = self.camera(name)
        return self.robot().joint_names(cam.mount) if cam.mount is not None else []

    def T_world_cam(self, name: str, q: np.ndarray | None = None) -> np.ndarray:
        """Pose of camera ``name``.

        Args:
            name: camera name.
            q: (..., n) joint positions for ``joint_names(name)``; required for a mounted camera.
                With q given, a fixed camera's pose is broadcast to (..., 4, 4).

        Returns:
            T_world_cam: (4, 4) or (..., 4, 4).
        """
        cam = self.camera(name)
        if cam.mount is not None and cam.T_link_cam is None:
            raise InputError(f"camera '{name}' is mounted on {cam.mount} but has no T_link_cam yet: calibrate it with "
                             "anyview calib handeye (or calib rig)", source=self.source)
        if not cam.has_pose:
            raise InputError(f"camera '{name}' has intrinsics but no pose yet: calibrate it with anyview calib "
                             "handeye", source=self.source)
        if not cam.is_mounted:
            if q is None:
                return np.array(cam.T_world_cam)
            return np.broadcast_to(cam.T_world_cam, np.shape(q)[:-1] + (4, 4)).copy()
        if q is None:
            raise InputError(f"camera '{name}' is mounted on {cam.mount}: its pose needs joint positions",
                             source=self.source)
        return compose(self.robot().fk(q, cam.mount), cam.T_link_cam)

    def with_camera(self, cam: RigCamera) -> "Rig":
        """A copy with ``cam`` added or replaced (order kept)."""
        cameras = dict(self.cameras)
        cameras[cam.name] = cam
        return replace(self, cameras=cameras)


# ---- reading ---------------------------------------------------------------------------------

def _matrix(value: Any, shape: tuple[int, ...], *, src, camera, key) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"must be a {'x'.join(map(str, shape))} matrix of numbers", source=src,
                         camera=camera, key=key) from None
    if a.shape != shape:
        raise InputError(f"must be {'x'.join(map(str, shape))}, got shape {a.shape}", source=src,
                         camera=camera, key=key)
    if not np.all(np.isfinite(a)):
        raise InputError("contains NaN or infinity", source=src, camera=camera, key=key)
    return a


def positive_int(value: Any, *, src, camera, key) -> int:
    """A camera size given in a file: a whole positive number (``64.0`` is 64, ``64.7`` is refused, not cut to 64)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not float(value).is_integer() \
            or value <= 0:
        raise InputError(f"must be a positive integer, got {value!r}", source=src, camera=camera, key=key)
    return int(value)


def camera_from_file(*, width: int, height: int, model: Any, K: np.ndarray, dist: np.ndarray, src,
                     camera: str, check_principal: bool = True) -> Camera:
    """A Camera given in a file (a rig, an episode.json), checked as one.

    Besides what ``Camera`` itself refuses, a principal point outside the image is refused (unless
    ``check_principal`` is False: a camera about to be calibrated again): it is a K for another
    resolution, and rays from it are silently wrong.

    Raises:
        InputError: naming ``src``, ``camera`` and the key (width, height, model, K or dist).
    """
    try:
        cam = Camera(width=width, height=height, model=model, K=K, dist=dist)
    except ValueError as exc:
        key, _, msg = str(exc).partition(": ")
        raise InputError(msg, source=src, camera=camera, key=key) from None
    problem = cam.principal_point_problem() if check_principal else None
    if problem is not None:
        raise InputError(problem[1], source=src, camera=camera, key=problem[0])
    return cam


def rig_from_dict(data: Any, *, source: str | Path | None = None, check_mounts: bool = True,
                  replacing: str | None = None) -> Rig:
    """Build and validate a Rig from parsed YAML (the layout of CONTRACT.md).

    ``replacing``: a camera whose intrinsics the caller is about to calibrate again (``calib
    intrinsics --rig``): its principal point is not checked against its image (an old K of another
    resolution is what the calibration replaces).

    Raises:
        InputError: naming the file, the camera and the key of the first problem found.
    """
    src = None if source is None else Path(source)
    if not isinstance(data, dict):
        raise InputError("a rig file must be a YAML mapping with 'version' and 'cameras'", source=src)
    if data.get("version") != RIG_VERSION:
        raise InputError(f"unsupported or missing version {data.get('version')!r} (expected {RIG_VERSION})",
                         source=src, key="version")
    urdf = None
    links = None
    joint_offsets = None
    origin_offsets = None
    robot = data.get("robot")
    if isinstance(robot, dict) and "urdf" not in robot and "links" in robot:
        if not isinstance(robot["links"], list) or not robot["links"] or \
                not all(isinstance(x, str) and x for x in robot["links"]):
            raise InputError("must be a non-empty list of link names", source=src, key="robot.links")
        links = tuple(robot["links"])
        robot = None
    if robot is not None:
        if not isinstance(robot, dict) or not isinstance(robot.get("urdf"), str):
            raise InputError("robot must be a mapping with a 'urdf' string (or, for a robot known only by logged "
                             "poses, 'links')", source=src, key="robot.urdf")
        urdf = robot["urdf"]
        if urdf.startswith(BUILTIN_PREFIX) and urdf[len(BUILTIN_PREFIX):] not in BUILTIN_URDFS:
            raise InputError(f"unknown builtin robot '{urdf}' (known: "
                             f"{', '.join(BUILTIN_PREFIX + n for n in sorted(BUILTIN_URDFS))})", source=src,
                             key="robot.urdf")
        if not urdf.startswith(BUILTIN_PREFIX) and not Path(urdf).is_absolute():
            urdf = str(((src.parent if src else Path.cwd()) / urdf).resolve())
        offsets = robot.get("joint_offsets_rad")
        if offsets is not None:
            if not isinstance(offsets, dict) or not all(
                    isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                    for k, v in offsets.items()):
                raise InputError("must map joint names to finite numbers (rad)", source=src,
                                 key="robot.joint_offsets_rad")
            try:
                OffsetRobot(load_robot(urdf), {k: float(v) for k, v in offsets.items()})
            except ValueError as exc:
                raise InputError(str(exc), source=src, key="robot.joint_offsets_rad") from None
            joint_offsets = {k: float(v) for k, v in offsets.items()} or None
        origins = robot.get("origin_offsets_m")
        if origins is not None:
            def number(v):
                return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
            if not isinstance(origins, dict) or not all(
                    isinstance(k, str) and isinstance(v, list) and len(v) == 3 and all(map(number, v))
                    for k, v in origins.items()):
                raise InputError("must map joint names to [x, y, z] (finite numbers, m)", source=src,
                                 key="robot.origin_offsets_m")
            try:
                OffsetRobot(load_robot(urdf), None, {k: v for k, v in origins.items()})
            except ValueError as exc:
                raise InputError(str(exc), source=src, key="robot.origin_offsets_m") from None
            origin_offsets = {k: tuple(float(x) for x in v) for k, v in origins.items()} or None
    cams = data.get("cameras")
    if not isinstance(cams, dict) or not cams:
        raise InputError("needs a non-empty 'cameras' mapping", source=src, key="cameras")
    cameras: dict[str, RigCamera] = {}
    robot_obj = None
    for name, c in cams.items():
        name = str(name)
        if name in cameras:                      # YAML's 1 and "1" are two keys, one camera name
            raise InputError("the camera name is given twice", source=src, camera=name)
        if not isinstance(c, dict):
            raise InputError("must be a mapping", source=src, camera=name)
        for req in ("width", "height", "model", "K"):
            if req not in c:
                raise InputError("is missing", source=src, camera=name, key=req)
        width = positive_int(c["width"], src=src, camera=name, key="width")
        height = positive_int(c["height"], src=src, camera=name, key="height")
        model = c["model"]
        K = _matrix(c["K"], (3, 3), src=src, camera=name, key="K")
        dist_raw = c.get("dist")
        if dist_raw is None:
            if model != "pinhole":
                raise InputError(f"is missing (model {model} needs distortion coefficients)", source=src,
                                 camera=name, key="dist")
            dist_raw = []
        if not isinstance(dist_raw, list):
            raise InputError("must be a list of numbers", source=src, camera=name, key="dist")
        dist = _matrix(dist_raw, (len(dist_raw),), src=src, camera=name, key="dist")
        camera = camera_from_file(width=width, height=height, model=model, K=K, dist=dist, src=src, camera=name,
                                  check_principal=name != replacing)
        fixed, mounted = "T_world_cam" in c, ("mount" in c or "T_link_cam" in c)
        if fixed and mounted:
            raise InputError("has both T_world_cam (a fixed camera) and mount/T_link_cam (a mounted one)",
                             source=src, camera=name)
        poses = {}
        for key in ("T_world_cam", "T_link_cam"):
            if key in c:
                T = _matrix(c[key], (4, 4), src=src, camera=name, key=key)
                problem = transform_problem(T)
                if problem:
                    raise InputError(problem, source=src, camera=name, key=key)
                poses[key] = T
        mount = None
        if mounted:
            if "mount" not in c or not isinstance(c["mount"], str):
                raise InputError("a mounted camera needs a link name", source=src, camera=name, key="mount")
            # mount without T_link_cam: a wrist camera before its hand-eye calibration (a session's rig)
            mount = c["mount"]
            if links is not None:
                if mount not in links:
                    raise InputError(f"link '{mount}' is not among the robot's links ({', '.join(links)})",
                                     source=src, camera=name, key="mount")
            elif check_mounts:
                if robot_obj is None:
                    try:
                        robot_obj = load_robot(urdf or DEFAULT_ROBOT)
                    except InputError as exc:
                        src_urdf = exc.source or ""
                        detail = f"{src_urdf}: {exc.detail}" if src_urdf else exc.detail
                        raise InputError(detail, source=src, key="robot.urdf") from None
                if mount not in robot_obj.links:
                    raise InputError(f"link '{mount}' is not in the robot {robot_obj.path.name} "
                                     f"(links: {', '.join(robot_obj.links)})", source=src, camera=name, key="mount")
        calibration = c.get("calibration") or {}
        if not isinstance(calibration, dict):
            raise InputError("must be a mapping", source=src, camera=name, key="calibration")
        cameras[name] = RigCamera(name=name, camera=camera, T_world_cam=poses.get("T_world_cam"), mount=mount,
                                  T_link_cam=poses.get("T_link_cam"), calibration=calibration)
    return Rig(cameras=cameras, urdf=urdf, source=src, links=links, joint_offsets_rad=joint_offsets,
               origin_offsets_m=origin_offsets)


def load_rig(path: str | Path, *, replacing: str | None = None) -> Rig:
    """Read and validate a rig file (``replacing``: see ``rig_from_dict``).

    Raises:
        InputError: missing or unreadable file, invalid YAML, or any invalid value (naming the
            camera and key).
    """
    return rig_from_dict(read_rig_file(path), source=path, replacing=replacing)


def read_rig_file(path: str | Path) -> Any:
    """The parsed YAML of a rig file, not yet validated (``rig_from_dict`` does that): for a reader that
    completes entries first (a calibration session's cameras without intrinsics, ``calib.session``).

    Raises:
        InputError: missing or unreadable file, invalid YAML.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("rig file not found", source=path)
    try:
        data = load_yaml(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"invalid YAML{where}: {getattr(exc, 'problem', None) or exc}", source=path) from None
    except UnicodeDecodeError:
        raise InputError("not a text file", source=path) from None
    return data


# ---- writing ---------------------------------------------------------------------------------

def _plain(value: Any) -> Any:
    """numpy -> plain Python for YAML; floats stay exact (repr round-trips)."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def rig_to_dict(rig: Rig, *, relative_to: str | Path | None = None, calibration: dict | None = None) -> dict:
    """The YAML mapping of a rig. A URDF path is written relative to ``relative_to`` if given;
    ``calibration`` is a rig-level mapping (e.g. ``session`` from ``calib rig``; readers ignore it)."""
    out: dict[str, Any] = {"version": RIG_VERSION}
    if rig.urdf is not None:
        urdf = rig.urdf
        if not urdf.startswith(BUILTIN_PREFIX) and relative_to is not None:
            import os
            urdf = os.path.relpath(urdf, Path(relative_to).resolve())
        out["robot"] = {"urdf": urdf}
    if rig.joint_offsets_rad:
        out.setdefault("robot", {"urdf": DEFAULT_ROBOT})["joint_offsets_rad"] = dict(rig.joint_offsets_rad)
    if rig.origin_offsets_m:
        out.setdefault("robot", {"urdf": DEFAULT_ROBOT})["origin_offsets_m"] = {
            k: [float(x) for x in v] for k, v in rig.origin_offsets_m.items()}
    if not (rig.joint_offsets_rad or rig.origin_offsets_m) and rig.urdf is None and rig.links is not None:
        out["robot"] = {"links": list(rig.links)}
    cams = {}
    for name, rc in rig.cameras.items():
        c: dict[str, Any] = {"width": rc.camera.width, "height": rc.camera.height, "model": rc.camera.model,
                             "K": rc.camera.K}
        if rc.camera.model != "pinhole":
            c["dist"] = rc.camera.dist
        if rc.mount is not None:
            c["mount"] = rc.mount
            if rc.T_link_cam is not None:
                c["T_link_cam"] = rc.T_link_cam
        elif rc.T_world_cam is not None:
            c["T_world_cam"] = rc.T_world_cam
        if rc.calibration:
            c["calibration"] = rc.calibration
        cams[name] = c
    out["cameras"] = cams
    if calibration:
        out["calibration"] = calibration
    return _plain(out)


def dump_rig(rig: Rig, *, relative_to: str | Path | None = None, calibration: dict | None = None) -> str:
    """Rig file text (rows of matrices in flow style)."""
    return yaml.safe_dump(rig_to_dict(rig, relative_to=relative_to, calibration=calibration), sort_keys=False,
                          default_flow_style=None, width=120)


def save_rig(rig: Rig, path: str | Path, *, calibration: dict | None = None) -> None:
    """Write a rig file atomically (``calibration``: an optional rig-level mapping)."""
    path = Path(path)
    write_text_atomic(path, dump_rig(rig, relative_to=path.parent if str(path.parent) else ".",
                                     calibration=calibration))
