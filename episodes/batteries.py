"""Camera batteries of the paper's arrangement, written as rig files with group names.

Cameras sit on a sphere around the workspace centre and look at it. Azimuth is measured in the
world (robot base) frame about +z from +x, around the workspace centre: 0 deg looks at the robot
from the far side of the table, +-90 deg from the sides. Elevation is above the table plane.

- Training cameras: azimuth uniform in +-90 deg, elevation 5-50 deg, FOV 40-50 deg.
- Test battery (17): ``seen-azimuth`` (4, inside the training range, at the task's seen
  elevations), ``edge-azimuth`` (4, 1-15 deg outside the range), ``far-azimuth`` (4, 31-61 deg
  outside), ``changed-fov`` (4, seen azimuths, FOV 26-32 deg), ``canonical`` (1, azimuth 0,
  elevation 30 deg, paired with every battery camera in two-view tests).
- A wrist camera on ``panda_hand``, looking past the fingers; or (``wrist_mounts``) that many
  wrist cameras mounted at random around the hand (``random_wrist_camera``).
- Lens variety (``aspects``, ``k1``; off by default): a camera's sensor may be wider than tall
  (4:3, 16:9) and is then stretched into the square image, as ``--resize square`` feeds a real
  camera, and may have radial distortion (OpenCV k1).

The rig file gets a top-level ``groups: {group: [camera, ...]}`` (rig readers ignore it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from rigtools.camera import Camera
from rigtools.errors import InputError
from rigtools.io import write_text_atomic
from rigtools.rig import Rig, RigCamera, dump_rig
from rigtools.se3 import make_transform, matrix_from_rpy

BatteryKind = Literal["train", "test", "canonical"]

# Workspace centre (world frame) and the seen elevations per task (the paper's Table II note).
WORKSPACE_CENTRE = {"PickCube-v1": (0.615, 0.0, 0.05), "PushCube-v1": (0.615, 0.0, 0.02),
                    "StackCube-v1": (0.615, 0.0, 0.04), "PegInsertionSide-v1": (0.615, 0.0, 0.1)}
SEEN_ELEVATION_DEG = {"PickCube-v1": (20.0, 36.0), "PegInsertionSide-v1": (36.0, 43.0)}


@dataclass(frozen=True)
class BatteryConfig:
    """Geometry of a battery (angles in degrees, distances in metres, square images)."""

    size_px: int = 256
    radius_m: tuple[float, float] = (0.9, 1.2)
    azimuth_deg: tuple[float, float] = (-90.0, 90.0)
    elevation_deg: tuple[float, float] = (5.0, 50.0)
    fov_deg: tuple[float, float] = (40.0, 50.0)
    changed_fov_deg: tuple[float, float] = (26.0, 32.0)
    edge_outside_deg: tuple[float, float] = (1.0, 15.0)
    far_outside_deg: tuple[float, float] = (31.0, 61.0)
    target_jitter_m: float = 0.03
    # lens variety (the defaults draw nothing, so batteries made before these fields are unchanged):
    aspects: tuple[float, ...] = (1.0,)          # sensor width / height, one drawn per camera
    k1: tuple[float, float] = (0.0, 0.0)         # OpenCV radial k1, uniform per camera
    wrist_mounts: int = 0                        # random wrist cameras (0: the one ``wrist_camera``)
    wrist_fov_deg: tuple[float, float] = (60.0, 90.0)   # their horizontal field of view


def look_at(eye: np.ndarray, target: np.ndarray, *, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """``T_world_cam`` of an OpenCV camera at ``eye`` looking at ``target`` (image up ~ ``up``).

    Returns:
        (4, 4).
    """
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def pinhole_for_fov(fov_deg: float, size_px: int) -> Camera:
    """A square pinhole camera with the given full field of view."""
    f = 0.5 * size_px / math.tan(math.radians(fov_deg) / 2)
    c = (size_px - 1) / 2
    return Camera(size_px, size_px, "pinhole", np.array([[f, 0, c], [0, f, c], [0, 0, 1.0]]), np.zeros(0))


def stretched_lens(hfov_deg: float, size_px: int, *, aspect: float = 1.0, k1: float = 0.0) -> Camera:
    """The square ``size_px`` image of a lens with horizontal field of view ``hfov_deg`` on a sensor
    ``aspect`` times wider than tall (square pixels), stretched to the square: fy = aspect * fx.
    ``k1`` != 0 gives an OpenCV model with that radial term (other coefficients 0)."""
    square = pinhole_for_fov(hfov_deg, size_px)
    if aspect == 1.0 and k1 == 0.0:
        return square
    K = square.K.copy()
    K[1, 1] *= aspect
    if k1 == 0.0:
        return Camera(size_px, size_px, "pinhole", K, np.zeros(0))
    return Camera(size_px, size_px, "opencv", K, np.array([k1, 0.0, 0.0, 0.0, 0.0]))


def _lens_draw(rng, config: "BatteryConfig") -> dict:
    """A camera's aspect and k1 (nothing drawn when the config asks for no variety)."""
    out = {}
    if config.aspects != (1.0,):
        out["aspect"] = float(config.aspects[int(rng.integers(len(config.aspects)))])
    if config.k1 != (0.0, 0.0):
        out["k1"] = _u(rng, config.k1)
    return out


def random_wrist_camera(name: str, rng: np.random.Generator, *, size_px: int, config: "BatteryConfig") -> RigCamera:
    """A camera on ``panda_hand`` at a random mount: 4-8 cm off the hand's axis, at most 50 deg around
    it from the hand's x axis either side (the fingers travel along y: a camera beside them sees
    only a finger), 0-4 cm behind the fingers' base, tilted 5-25 deg towards the axis (so the fingers
    and what they hold are in view), rolled at random about its optical axis (mounts differ by
    how the image is turned); field of view and lens as ``config``."""
    phi = math.radians(_u(rng, (-50.0, 50.0))) + (math.pi if rng.random() < 0.5 else 0.0)
    r, dz = _u(rng, (0.04, 0.08)), _u(rng, (0.0, 0.04))
    tilt, roll = math.radians(_u(rng, (5.0, 25.0))), _u(rng, (0.0, 2 * math.pi))
    p = np.array([r * math.cos(phi), r * math.sin(phi), dz])
    inward = -np.array([math.cos(phi), math.sin(phi), 0.0])
    z = math.cos(tilt) * np.array([0.0, 0.0, 1.0]) + math.sin(tilt) * inward     # optical axis, in the hand frame
    x0 = np.cross(z, inward)
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z, x0)
    x, y = math.cos(roll) * x0 + math.sin(roll) * y0, -math.sin(roll) * x0 + math.cos(roll) * y0
    fov = _u(rng, config.wrist_fov_deg)
    lens = _lens_draw(rng, config)
    info = {"generator": "anyview data cameras", "fov_deg": fov, "mount_angle_deg": math.degrees(phi),
            "tilt_deg": math.degrees(tilt), "roll_deg": math.degrees(roll), **lens}
    return RigCamera(name=name, camera=stretched_lens(fov, size_px, **lens), mount="panda_hand",
                     T_link_cam=make_transform(np.stack([x, y, z], axis=1), p), calibration=info)


def orbit_camera(name: str, *, centre, azimuth_deg: float, elevation_deg: float, radius_m: float, fov_deg: float,
                 size_px: int, target_offset=(0.0, 0.0, 0.0), meta: dict | None = None, aspect: float = 1.0,
                 k1: float = 0.0) -> RigCamera:
    """A fixed camera on the sphere around ``centre`` looking at it (``fov_deg`` horizontal; lens as
    ``stretched_lens``)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    c = np.asarray(centre, float)
    eye = c + radius_m * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    T = look_at(eye, c + np.asarray(target_offset, float))
    info = {"generator": "anyview data cameras", "azimuth_deg": azimuth_deg, "elevation_deg": elevation_deg,
            "radius_m": radius_m, "fov_deg": fov_deg, **(meta or {})}
    if aspect != 1.0 or k1 != 0.0:
        info |= {"aspect": aspect, "k1": k1}
    return RigCamera(name=name, camera=stretched_lens(fov_deg, size_px, aspect=aspect, k1=k1), T_world_cam=T,
                     calibration=info)


def wrist_camera(*, size_px: int = 256, fov_deg: float = 70.0, name: str = "wrist") -> RigCamera:
    """A camera on ``panda_hand``, 6 cm off its axis, tilted 15 deg to look past the fingers."""
    R = matrix_from_rpy(np.array([0.0, math.radians(-15.0), 0.0]))
    T = make_transform(R, np.array([0.06, 0.0, 0.01]))
    return RigCamera(name=name, camera=pinhole_for_fov(fov_deg, size_px), mount="panda_hand", T_link_cam=T,
                     calibration={"generator": "anyview data cameras", "fov_deg": fov_deg})


def _u(rng, lo_hi) -> float:
    return float(rng.uniform(*lo_hi))


def _sign(rng) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def battery(kind: BatteryKind, *, task: str = "PickCube-v1", n: int = 16, wrist: bool = False, seed: int = 0,
            canonical: bool = False, config: BatteryConfig = BatteryConfig()) -> tuple[dict[str, RigCamera], dict[str, list[str]]]:
    """Cameras and groups of a battery.

    Args:
        kind: ``train`` (n random training cameras), ``test`` (the 17-camera battery) or ``canonical``.
        task: picks the workspace centre and the seen elevations.
        n: number of training cameras.
        wrist: add the wrist camera (group ``wrist``).
        canonical: add the canonical camera to a ``train`` battery (the test battery always has it).

    Returns:
        cameras: name -> RigCamera; groups: group -> camera names.
    """
    if task not in WORKSPACE_CENTRE:
        raise InputError(f"unknown task '{task}' (known: {', '.join(WORKSPACE_CENTRE)})", key="--task")
    rng = np.random.default_rng([seed, 7])
    centre = WORKSPACE_CENTRE[task]
    cams: dict[str, RigCamera] = {}
    groups: dict[str, list[str]] = {}
    az_lo, az_hi = config.azimuth_deg
    seen_el = SEEN_ELEVATION_DEG.get(task, (20.0, 36.0))

    def add(group: str, name: str, **kw):
        jitter = rng.uniform(-config.target_jitter_m, config.target_jitter_m, 3) * np.array([1, 1, 0.5])
        kw.setdefault("radius_m", _u(rng, config.radius_m))
        cams[name] = orbit_camera(name, centre=centre, size_px=config.size_px, target_offset=jitter,
                                  meta={"group": group}, **kw, **_lens_draw(rng, config))
        groups.setdefault(group, []).append(name)

    def add_canonical():
        add("canonical", "canonical", azimuth_deg=0.0, elevation_deg=30.0, radius_m=1.05,
            fov_deg=float(np.mean(config.fov_deg)))

    if kind == "train":
        if n <= 0:
            raise InputError(f"--n must be positive, got {n}")
        for i in range(n):
            add("train", f"train{i:02d}", azimuth_deg=_u(rng, config.azimuth_deg),
                elevation_deg=_u(rng, config.elevation_deg), fov_deg=_u(rng, config.fov_deg))
        if canonical:
            add_canonical()
    elif kind == "test":
        for i in range(4):
            add("seen-azimuth", f"seen{i}", azimuth_deg=_u(rng, (az_lo + 10, az_hi - 10)),
                elevation_deg=_u(rng, seen_el), fov_deg=_u(rng, config.fov_deg))
        for group, outside in (("edge-azimuth", config.edge_outside_deg), ("far-azimuth", config.far_outside_deg)):
            for i in range(4):
                o = _u(rng, outside)  # alternate sides of the training range
                az = az_hi + o if i % 2 == 0 else az_lo - o
                add(group, f"{group.split('-')[0]}{i}", azimuth_deg=az, elevation_deg=_u(rng, seen_el),
                    fov_deg=_u(rng, config.fov_deg))
        for i in range(4):
            add("changed-fov", f"fov{i}", azimuth_deg=_u(rng, (az_lo + 10, az_hi - 10)),
                elevation_deg=_u(rng, seen_el), fov_deg=_u(rng, config.changed_fov_deg))
        add_canonical()
    elif kind == "canonical":
        add_canonical()
    else:
        raise InputError(f"unknown battery kind '{kind}' (known: train, test, canonical)", key="--kind")
    if wrist and config.wrist_mounts:
        groups["wrist"] = [f"wrist{i:02d}" for i in range(config.wrist_mounts)]
        for name in groups["wrist"]:
            cams[name] = random_wrist_camera(name, rng, size_px=config.size_px, config=config)
    elif wrist:
        cams["wrist"] = wrist_camera(size_px=config.size_px)
        groups["wrist"] = ["wrist"]
    return cams, groups


def battery_to_yaml(cameras: dict[str, RigCamera], groups: dict[str, list[str]]) -> str:
    """Rig-file YAML of a battery, with its ``groups``."""
    text = dump_rig(Rig(cameras=cameras, urdf="builtin:franka_panda"))
    return text + yaml.safe_dump({"groups": groups}, sort_keys=False)


def save_battery(path: str | Path, cameras: dict[str, RigCamera], groups: dict[str, list[str]]) -> None:
    write_text_atomic(path, battery_to_yaml(cameras, groups))


def rig_groups(path: str | Path, camera_names) -> dict[str, str]:
    """camera -> group from a rig file's optional ``groups`` (a camera without one is its own group)."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    groups = data.get("groups") or {}
    if not isinstance(groups, dict):
        raise InputError("must be a mapping of group name to camera names", source=path, key="groups")
    out = {}
    for g, names in groups.items():
        if not isinstance(names, list):
            raise InputError("must list camera names", source=path, key=f"groups.{g}")
        for name in names:
            out[str(name)] = str(g)
    return {c: out.get(c, c) for c in camera_names}
