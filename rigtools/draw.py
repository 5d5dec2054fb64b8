"""A 3D picture of a rig: the robot as a kinematic chain, camera frustums, calibration boards.

Geometry first (pure functions returning arrays in the world frame), then one plotting
function that draws a ``RigScene`` from two viewpoints into one PNG (matplotlib, Agg canvas, no
pyplot state touched). ``anyview rig show`` and the hand-eye report both draw through here.

- Robot: the origins of the links from the base to an end link, joined by segments (meshes are
  not needed to see where the arm is). Link origins are FK of each link on the chain, so the
  last point is exactly ``FK(q, end_link)``.
- Camera: a pyramid with its apex at the camera centre and its base the image's outer border
  (pixel edges ``-0.5`` and ``W - 0.5``, ``H - 0.5``) back-projected through the full lens model to
  depth ``z = depth_m`` in the OpenCV camera frame (x right, y down, z forward). The top edge of
  the image (v = -0.5) is drawn thicker so that up and down can be told apart.
- Board: the printed area of the target, a rectangle ``(x_min, x_max, y_min, y_max)`` at z = 0
  in the board frame, placed by ``T_world_board``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera
from .io import atomic_path
from .robot import Robot
from .se3 import transform_points

DEFAULT_DEPTH_M = 0.1
DPI = 110
# Two viewpoints (elevation, azimuth) in degrees: a three-quarter view from the front-left and a
# steeper one from the other side, so that depth hidden in one is visible in the other.
VIEWS_DEG = ((22.0, -58.0), (35.0, 35.0))
CAMERA_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                  "tab:olive", "tab:cyan")


# ---- geometry --------------------------------------------------------------------------------

def image_corner_pixels(camera: Camera) -> np.ndarray:
    """(4, 2) pixel coordinates of the image's outer corners: top-left, top-right, bottom-right,
    bottom-left (OpenCV pixels: the centre of the top-left pixel is (0, 0))."""
    w, h = camera.width - 0.5, camera.height - 0.5
    return np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])


def frustum_corners(camera: Camera, T_world_cam: np.ndarray, *, depth_m: float = DEFAULT_DEPTH_M) -> np.ndarray:
    """The apex and the four image corners of a camera's viewing pyramid, in the world frame.

    The corners are the image corners (``image_corner_pixels``) back-projected through the full
    lens model to the plane ``z = depth_m`` of the camera frame; where the lens model has no
    inverse at a corner, that corner uses the pinhole part (``K^-1``) alone.

    Args:
        camera: intrinsic model.
        T_world_cam: (..., 4, 4) camera poses.
        depth_m: distance of the pyramid's base along the optical axis (metres, > 0).

    Returns:
        (..., 5, 3): the camera centre, then top-left, top-right, bottom-right, bottom-left.
    """
    if not depth_m > 0:
        raise ValueError(f"depth_m must be > 0, got {depth_m}")
    uv = image_corner_pixels(camera)
    d = camera.unproject(uv)                                    # (4, 3) unit directions
    bad = ~np.all(np.isfinite(d), axis=1)
    if bad.any():
        xy = camera.pixels_to_normalized(uv[bad])
        d[bad] = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    p_cam = np.concatenate([np.zeros((1, 3)), d * (depth_m / d[:, 2:3])], axis=0)   # (5, 3)
    T = np.asarray(T_world_cam, dtype=np.float64)
    return transform_points(T, p_cam)


def optical_axis_points(T_world_cam: np.ndarray, *, depth_m: float) -> np.ndarray:
    """(..., 3) the point at ``depth_m`` on each camera's optical axis (camera +z), in the world."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    return T[..., :3, 3] + depth_m * T[..., :3, 2]


def frustum_segments(corners: np.ndarray) -> np.ndarray:
    """(..., 8, 2, 3) line segments of pyramids from ``frustum_corners``: four edges from the apex,
    then the image border (top edge first)."""
    c = np.asarray(corners)
    apex = np.broadcast_to(c[..., :1, :], c[..., 1:, :].shape)
    rays = np.stack([apex, c[..., 1:, :]], axis=-2)                         # (..., 4, 2, 3)
    border = np.stack([c[..., 1:, :], np.roll(c[..., 1:, :], -1, axis=-2)], axis=-2)
    return np.concatenate([rays, border], axis=-3)


def chain_links(robot: Robot, end_link: str) -> list[str]:
    """Links from the base to ``end_link``, base first (the points a chain drawing joins)."""
    return [robot.base_link] + [j.child for j in robot.chain(end_link)]


def default_end_link(robot: Robot) -> str:
    """The link with the longest chain from the base (the tool end of a serial arm); ties go to
    the link listed first in the URDF."""
    return max(robot.links, key=lambda link: len(robot.chain(link)))


def chain_points(robot: Robot, q: np.ndarray, *, end_link: str) -> np.ndarray:
    """Link origins along the chain to ``end_link`` through FK.

    Args:
        robot: the robot.
        q: (..., n) joint positions for ``robot.joint_names(end_link)``.
        end_link: last link of the chain.

    Returns:
        (..., L, 3) world positions of ``chain_links(robot, end_link)``; the last one is
        ``FK(q, end_link)[..., :3, 3]``.
    """
    q = np.asarray(q, dtype=np.float64)
    names = robot.joint_names(end_link)
    if q.shape[-1:] != (len(names),):
        raise ValueError(f"the chain to {end_link} needs {len(names)} joint values, got shape {q.shape}")
    points = []
    for link in chain_links(robot, end_link):
        n = len(robot.joint_names(link))                # a prefix of names on a serial chain
        points.append(robot.fk(q[..., :n], link)[..., :3, 3])
    return np.stack(points, axis=-2)


def board_outline(extent: tuple[float, float, float, float], T_world_board: np.ndarray) -> np.ndarray:
    """(..., 4, 3) corners of a board's printed area in the world frame.

    Args:
        extent: (x_min, x_max, y_min, y_max) of the board in its own frame (metres, z = 0).
        T_world_board: (..., 4, 4) board poses.
    """
    x0, x1, y0, y1 = extent
    p = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    return transform_points(np.asarray(T_world_board, dtype=np.float64), p)


def pose_subset(n: int, max_poses: int) -> np.ndarray:
    """Indices of at most ``max_poses`` of ``n`` poses, evenly spread, first and last included."""
    if n <= max_poses:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_poses)).astype(int))


# ---- the scene -------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CameraShape:
    """One camera's pyramids.

    Attributes:
        name: camera name.
        corners: (P, 5, 3) ``frustum_corners`` at each drawn pose (P = 1 for a fixed camera).
        mounted: the camera rides on a link (drawn at every robot pose).
        axis_ends: (P, 3) points on each pose's optical axis up to which a thin dashed line is
            drawn from the camera centre (e.g. the board's distance), or None.
    """

    name: str
    corners: np.ndarray
    mounted: bool = False
    axis_ends: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class RigScene:
    """Everything a rig picture shows, in the world frame (metres).

    Attributes:
        chains: (P, L, 3) link origins of the robot at each drawn pose, or None.
        link_frames: (P, 4, 4) poses of one link drawn as small axes (e.g. logged flange poses when
            no joint angles are known), or None.
        cameras: the cameras.
        boards: (B, 4, 3) board outlines, or None.
        title: figure title.
        notes: lines printed under the title (what is drawn, what was left out).
    """

    chains: np.ndarray | None = None
    link_frames: np.ndarray | None = None
    cameras: tuple[CameraShape, ...] = ()
    boards: np.ndarray | None = None
    title: str = "rig"
    notes: tuple[str, ...] = field(default_factory=tuple)

    def points(self) -> np.ndarray:
        """(M, 3) every drawn point (for the axis limits)."""
        parts = [np.zeros((1, 3))]                                  # the world origin is always shown
        if self.chains is not None:
            parts.append(np.asarray(self.chains).reshape(-1, 3))
        if self.link_frames is not None:
            parts.append(np.asarray(self.link_frames)[:, :3, 3])
        for c in self.cameras:
            parts.append(np.asarray(c.corners).reshape(-1, 3))
            if c.axis_ends is not None:
                parts.append(np.asarray(c.axis_ends).reshape(-1, 3))
        if self.boards is not None:
            parts.append(np.asarray(self.boards).reshape(-1, 3))
        pts = np.concatenate(parts)
        return pts[np.all(np.isfinite(pts), axis=1)]


# ---- plotting --------------------------------------------------------------------------------

def _equal_limits(ax, pts: np.ndarray) -> float:
    """Axis limits around ``pts`` with one scale on all three axes; returns the largest half-range."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2
    half = (hi - lo) / 2 * 1.1
    half = np.maximum(half, max(0.4 * float(half.max()), 0.08))   # no axis squashed flat
    for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(centre[k] - half[k], centre[k] + half[k])
    ax.set_box_aspect(tuple(half / half.max()))
    return float(half.max())


def _draw(ax, scene: RigScene, axis_len: float) -> list:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    handles = []
    for k, (colour, label) in enumerate((("r", "x"), ("g", "y"), ("b", "z"))):
        e = np.zeros(3)
        e[k] = axis_len
        ax.plot([0, e[0]], [0, e[1]], [0, e[2]], color=colour, lw=2)
    ax.text(0, 0, -0.4 * axis_len, "world", fontsize=7, color="0.3")
    if scene.boards is not None and len(scene.boards):
        poly = Poly3DCollection(list(np.asarray(scene.boards)), facecolor=(0.2, 0.2, 0.2, 0.25),
                                edgecolor="0.2", lw=0.8)
        ax.add_collection3d(poly)
        handles.append(ax.plot([], [], color="0.2", lw=4, alpha=0.4, label="board")[0])
    if scene.chains is not None and len(scene.chains):
        chains = np.asarray(scene.chains)
        alpha = 0.9 if len(chains) == 1 else 0.55
        for c in chains:
            ax.plot(c[:, 0], c[:, 1], c[:, 2], color="0.25", lw=2.2, alpha=alpha, marker="o", ms=2.5,
                    solid_capstyle="round")
        handles.append(ax.plot([], [], color="0.25", lw=2.2, marker="o", ms=2.5,
                               label=f"robot ({len(chains)} pose{'s' * (len(chains) != 1)})")[0])
    if scene.link_frames is not None and len(scene.link_frames):
        F = np.asarray(scene.link_frames)
        for k, colour in enumerate(("r", "g", "b")):
            seg = np.stack([F[:, :3, 3], F[:, :3, 3] + 0.5 * axis_len * F[:, :3, k]], axis=1)
            ax.add_collection3d(Line3DCollection(list(seg), colors=colour, lw=1.2))
        handles.append(ax.plot([], [], color="0.4", lw=1.2, label=f"link poses ({len(F)})")[0])
    for i, cam in enumerate(scene.cameras):
        colour = CAMERA_COLOURS[i % len(CAMERA_COLOURS)]
        corners = np.asarray(cam.corners)
        seg = frustum_segments(corners)                             # (P, 8, 2, 3)
        ax.add_collection3d(Line3DCollection(list(seg[:, :4].reshape(-1, 2, 3)) + list(seg[:, 5:].reshape(-1, 2, 3)),
                                             colors=colour, lw=1.0))
        ax.add_collection3d(Line3DCollection(list(seg[:, 4]), colors=colour, lw=2.6))   # the image's top edge
        if cam.axis_ends is not None:
            axis = np.stack([corners[:, 0], np.asarray(cam.axis_ends)], axis=1)
            ax.add_collection3d(Line3DCollection(list(axis), colors=colour, lw=0.7, linestyles="dashed", alpha=0.7))
        ax.scatter(corners[:, 0, 0], corners[:, 0, 1], corners[:, 0, 2], color=colour, s=8)
        ax.text(*corners[0, 0], f" {cam.name}", color=colour, fontsize=8)
        kind = "mounted" if cam.mounted else "fixed"
        handles.append(ax.plot([], [], color=colour, lw=1.5, label=f"camera {cam.name} ({kind})")[0])
    ax.set_xlabel("x (m)", fontsize=8, labelpad=-2)
    ax.set_ylabel("y (m)", fontsize=8, labelpad=-2)
    ax.set_zlabel("z (m)", fontsize=8, labelpad=-2)
    ax.tick_params(labelsize=7, pad=0)
    return handles


def draw_scene(scene: RigScene, path: str | Path, *, views_deg=VIEWS_DEG) -> Path:
    """Draw ``scene`` from two (or more) viewpoints side by side into one PNG (written atomically).

    Args:
        scene: what to draw.
        path: output .png file.
        views_deg: (elevation, azimuth) pairs in degrees, one panel each.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    pts = scene.points()
    fig = Figure(figsize=(6.0 * len(views_deg), 6.4), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    handles = []
    for k, (elev, azim) in enumerate(views_deg):
        ax = fig.add_subplot(1, len(views_deg), k + 1, projection="3d")
        half = _equal_limits(ax, pts)
        handles = _draw(ax, scene, axis_len=max(0.08, 0.12 * half))
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(f"view: elevation {elev:g} deg, azimuth {azim:g} deg", fontsize=9)
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), fontsize=8, frameon=False)
    fig.suptitle(scene.title + ("\n" + "\n".join(scene.notes) if scene.notes else ""), fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return path
