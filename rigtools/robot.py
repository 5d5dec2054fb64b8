"""Robot kinematics from a URDF: float64 forward kinematics, single and batched.

``world`` is the robot base frame, the root link of the URDF (``panda_link0`` for the builtin
Franka Panda). ``builtin:franka_panda`` is a kinematic URDF shipped with this package, written
from Franka's published modified-DH table, so nothing is downloaded.

Two FK paths, both float64:
- ``Robot.fk`` (batched, pytorch-kinematics). pytorch-kinematics parses joint origins in float32
  and keeps the rounding after ``.to(float64)`` (~1e-7 m); the chain's offsets and axes are
  therefore replaced by the float64 origins yourdfpy reads.
- ``Robot.fk_reference`` (yourdfpy, one configuration at a time), the reference in tests.
``Robot.body_jacobian`` walks the same float64 origins in numpy (pytorch-kinematics' own Jacobian
reads its float32-parsed frames: ~1e-7 off).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import InputError

BUILTIN_PREFIX = "builtin:"
BUILTIN_URDFS = {"franka_panda": "franka_panda.urdf"}
# Values this far outside a joint's limits are rejected: real encoders never report them, and a
# log in degrees or with swapped columns lands there.
JOINT_LIMIT_TOL = 1e-3


def resolve_urdf(spec: str, *, base_dir: str | Path | None = None) -> Path:
    """Turn a rig file's ``robot.urdf`` (``builtin:NAME`` or a path) into a file path.

    Relative paths are relative to ``base_dir`` (the folder of the rig file).
    """
    if spec.startswith(BUILTIN_PREFIX):
        name = spec[len(BUILTIN_PREFIX):]
        if name not in BUILTIN_URDFS:
            raise ValueError(f"unknown builtin robot '{name}' (known: {', '.join(sorted(BUILTIN_URDFS))})")
        return Path(str(resources.files("rigtools") / "data" / BUILTIN_URDFS[name]))
    path = Path(spec)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    return path


@dataclass(frozen=True)
class JointInfo:
    """One URDF joint: origin ``T_parent_child`` at zero position, axis in the child frame."""

    name: str
    type: str            # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    T_parent_child0: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float

    @property
    def movable(self) -> bool:
        return self.type != "fixed"


class Robot:
    """A kinematic tree read from a URDF.

    Args:
        urdf_path: path to the URDF file (meshes are not loaded).
    """

    def __init__(self, urdf_path: str | Path):
        import yourdfpy  # local: importing trimesh is slow and only needed here

        self.path = Path(urdf_path)
        if not self.path.is_file():
            raise InputError("URDF file not found", source=self.path)
        import warnings
        import xml.etree.ElementTree as ET

        try:                  # strictly first: yourdfpy would print its parser's complaint and read what it can
            ET.parse(self.path)
        except ET.ParseError as exc:
            raise InputError(f"malformed URDF (not well-formed XML: {exc})", source=self.path) from None
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):   # a zero axis: refused below, in one line
                warnings.simplefilter("ignore")
                self._urdf = yourdfpy.URDF.load(str(self.path), load_meshes=False, build_scene_graph=True,
                                                build_collision_scene_graph=False, load_collision_meshes=False)
        except Exception as exc:  # yourdfpy raises many kinds on malformed XML
            raise InputError(f"cannot read URDF: {exc}", source=self.path) from None
        self.joints: dict[str, JointInfo] = {}
        for j in self._urdf.robot.joints:
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
            axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=np.float64)
            if not np.all(np.isfinite(origin)):
                raise InputError(f"joint '{j.name}' has a non-finite origin", source=self.path)
            if j.type != "fixed":
                if not (np.all(np.isfinite(axis)) and np.linalg.norm(axis) > 1e-9):
                    # normalising it would give NaN rays and poses downstream, with exit 0
                    raise InputError(f"joint '{j.name}' has a zero or non-finite axis {axis.tolist()}",
                                     source=self.path)
                axis = axis / np.linalg.norm(axis)
            lim = j.limit
            if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None:
                lower, upper = -np.inf, np.inf
            else:
                lower, upper = float(lim.lower), float(lim.upper)
            if j.type not in ("revolute", "continuous", "prismatic", "fixed"):
                raise InputError(f"joint '{j.name}' has unsupported type '{j.type}'", source=self.path)
            self.joints[j.name] = JointInfo(j.name, j.type, j.parent, j.child, origin, axis, lower, upper)
        self._joint_by_child = {j.child: j for j in self.joints.values()}
        self.links: tuple[str, ...] = tuple(link.name for link in self._urdf.robot.links)
        roots = [name for name in self.links if name not in self._joint_by_child]
        if len(roots) != 1:
            raise InputError(f"a URDF needs exactly one root link, found {roots}", source=self.path)
        self.base_link: str = roots[0]
        for link in self.links:                   # a tree: every link reaches the root (a loop never would)
            seen = {link}
            while link != self.base_link:
                link = self._joint_by_child[link].parent
                if link in seen:
                    raise InputError(f"the joints form a loop through link '{link}': a URDF is a tree",
                                     source=self.path)
                seen.add(link)

    def __repr__(self) -> str:
        return f"Robot({self.path.name}, base={self.base_link}, {len(self.links)} links)"

    # -- structure --------------------------------------------------------------------------
    def chain(self, link: str) -> list[JointInfo]:
        """The joints from the base link to ``link``, base first."""
        if link not in self.links:
            raise KeyError(link)
        out = []
        while link != self.base_link:
            j = self._joint_by_child[link]
            out.append(j)
            link = j.parent
        return out[::-1]

    def joint_names(self, link: str) -> list[str]:
        """Names of the movable joints that move ``link``, base first: the columns FK needs."""
        return [j.name for j in self.chain(link) if j.movable]

    def joint_limits(self, link: str) -> np.ndarray:
        """(n, 2) lower and upper limits of ``joint_names(link)``."""
        return np.array([[j.lower, j.upper] for j in self.chain(link) if j.movable])

    # -- forward kinematics -----------------------------------------------------------------
    @functools.lru_cache(maxsize=16)
    def _pk_chain(self, link: str):
        import pytorch_kinematics as pk
        import torch

        chain = pk.build_serial_chain_from_urdf(self.path.read_text(), end_link_name=link,
                                                root_link_name=self.base_link).to(dtype=torch.float64)
        # replace float32-rounded origins and axes by yourdfpy's float64 ones
        for idx, frame_name in chain.idx_to_frame.items():
            chain.link_offsets[idx] = None
            joint = self._joint_by_child.get(frame_name)
            chain.joint_offsets[idx] = (None if joint is None
                                        else torch.from_numpy(joint.T_parent_child0.copy())[None])
        names = chain.get_joint_parameter_names()
        for i, name in enumerate(names):
            chain.axes[i] = torch.from_numpy(self.joints[name].axis.copy())
        if names != self.joint_names(link):
            raise RuntimeError(f"pytorch-kinematics joint order {names} differs from URDF order")
        return chain

    def fk(self, q: np.ndarray, link: str) -> np.ndarray:
        """Batched forward kinematics in float64.

        Args:
            q: (..., n) joint positions for ``joint_names(link)`` (radians / metres).
            link: the link whose pose is wanted.

        Returns:
            T_world_link: (..., 4, 4) float64.
        """
        import torch

        names = self.joint_names(link)
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1:] != (len(names),):
            raise ValueError(f"FK of {link} needs {len(names)} joint values ({', '.join(names)}), "
                             f"got shape {q.shape}")
        batch = q.shape[:-1]
        if not names:
            return np.broadcast_to(self.fk_reference(np.zeros(0), link), batch + (4, 4)).copy()
        with torch.no_grad():
            T = self._pk_chain(link).forward_kinematics(torch.from_numpy(q.reshape(-1, len(names)))).get_matrix()
        return T.numpy().reshape(batch + (4, 4))

    def body_jacobian(self, q: np.ndarray, link: str) -> np.ndarray:
        """Batched Jacobian of ``T_world_link`` in the link's own frame, float64.

        ``fk(q + dq) ~= fk(q) @ se3_exp(J @ dq)`` (``rigtools.se3.se3_exp``, gtsam's order: rotation
        then translation, both in ``link``'s axes): what a constant joint offset does to each pose.

        Args:
            q: (..., n) joint positions for ``joint_names(link)``.
            link: the link whose pose is differentiated.

        Returns:
            J_link_q: (..., 6, n).
        """
        names, batch, flat = self._joint_batch(q, link, "the Jacobian")
        # Along the float64 chain (pytorch-kinematics' own Jacobian walks its float32-parsed frames,
        # good to ~1e-7 only): each movable joint's axis a and a point p on it, in world, then the
        # link's body twist per joint: w = R^T a, v = R^T (a x (t - p)); prismatic: w = 0, v = R^T a.
        T = np.broadcast_to(np.eye(4), (len(flat), 4, 4)).copy()
        axes, points, prismatic, k = [], [], [], 0
        for joint in self.chain(link):
            T = T @ joint.T_parent_child0
            if joint.movable:
                axes.append(T[:, :3, :3] @ joint.axis)                                   # (B, 3)
                points.append(T[:, :3, 3].copy())
                prismatic.append(joint.type == "prismatic")
                T = T @ _joint_motion(joint, flat[:, k])
                k += 1
        Rt, t = np.transpose(T[:, :3, :3], (0, 2, 1)), T[:, :3, 3]
        cols = []
        for a, p, slide in zip(axes, points, prismatic):
            w, v = (np.zeros_like(a), a) if slide else (a, np.cross(a, t - p))
            cols.append(np.concatenate([(Rt @ w[..., None])[..., 0], (Rt @ v[..., None])[..., 0]], axis=-1))
        J = np.stack(cols, axis=-1)                                                      # (B, 6, n): w then v, link
        return J.reshape(batch + (6, len(names)))

    def fk_with_origin_offsets(self, q: np.ndarray, link: str, origin_offsets_m: np.ndarray) -> np.ndarray:
        """FK (numpy, float64) with each joint origin on the chain to ``link`` moved: a real arm's link
        lengths against its nominal model.

        Args:
            q: (B, n) or (n,) joint positions for ``joint_names(link)``.
            origin_offsets_m: (J, 3) added to the translation of each joint origin of ``chain(link)``
                (fixed joints included), base first, in the origin's parent frame.

        Returns:
            T_world_link: (B, 4, 4).
        """
        chain = self.chain(link)
        offsets = np.asarray(origin_offsets_m, dtype=np.float64)
        if offsets.shape != (len(chain), 3):
            raise ValueError(f"{link}'s chain has {len(chain)} joints: origin offsets must be ({len(chain)}, 3), "
                             f"got {offsets.shape}")
        return self._walk(np.atleast_2d(np.asarray(q, dtype=np.float64)), link, offsets)[0]

    def _walk(self, flat: np.ndarray, link: str, offsets: np.ndarray | None = None) -> tuple[np.ndarray, list]:
        """FK (numpy) of ``flat`` (B, n) along ``chain(link)``, each origin's translation moved by ``offsets``
        (J, 3) if given: ``T_world_link`` (B, 4, 4) and, per movable joint, the world rotation (B, 3, 3) of its
        origin's parent frame."""
        T = np.broadcast_to(np.eye(4), (len(flat), 4, 4)).copy()
        R_parent, k = [], 0
        for j, joint in enumerate(self.chain(link)):
            if joint.movable:
                R_parent.append(T[:, :3, :3].copy())
            O = joint.T_parent_child0
            if offsets is not None:
                O = O.copy()
                O[:3, 3] += offsets[j]
            T = T @ O
            if joint.movable:
                T = T @ _joint_motion(joint, flat[:, k])
                k += 1
        return T, R_parent

    def _joint_batch(self, q: np.ndarray, link: str, what: str) -> tuple[list[str], tuple, np.ndarray]:
        """``joint_names(link)``, the batch shape of ``q`` (..., n) and ``q`` as (B, n) float64; a ValueError
        naming ``what`` needs them when the last axis is not n."""
        names = self.joint_names(link)
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1:] != (len(names),):
            raise ValueError(f"{what} of {link} needs {len(names)} joint values, got shape {q.shape}")
        return names, q.shape[:-1], q.reshape(-1, len(names))

    def origin_jacobian(self, q: np.ndarray, link: str) -> np.ndarray:
        """Batched Jacobian of ``T_world_link`` in the link's own frame with respect to a translation of each
        movable joint's origin on the chain (in that origin's parent frame, the URDF's ``origin xyz``).

        Moving joint j's origin by ``d`` moves the link by the pure translation ``R_j^T d`` in its own frame,
        ``R_j`` the rotation from the origin's parent frame to the link (at ``q``): ``fk'(q) ~=
        fk(q) @ se3_exp(J @ d)``, exact for a translation (gtsam's order: rotation rows zero).

        Args:
            q: (..., n) joint positions for ``joint_names(link)``.
            link: the link whose pose is differentiated.

        Returns:
            J_link_origins: (..., 6, 3 n), the origins of ``joint_names(link)`` in order, x y z each.
        """
        names, batch, flat = self._joint_batch(q, link, "the origin Jacobian")
        T, R_parent = self._walk(flat, link)
        R_link_t = np.transpose(T[:, :3, :3], (0, 2, 1))
        J = np.zeros((len(flat), 6, 3 * len(names)))
        for j, Rp in enumerate(R_parent):
            J[:, 3:, 3 * j:3 * j + 3] = R_link_t @ Rp                  # R_j^T = R_link^T R_parent (world axes)
        return J.reshape(batch + (6, 3 * len(names)))

    def fk_reference(self, q: np.ndarray, link: str) -> np.ndarray:
        """FK of one configuration through yourdfpy (the reference implementation).

        Args:
            q: (n,) joint positions for ``joint_names(link)``.

        Returns:
            T_world_link: (4, 4).
        """
        names = self.joint_names(link)
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        cfg = {name: float(v) for name, v in zip(names, q)}
        self._urdf.update_cfg(cfg)
        return np.array(self._urdf.get_transform(frame_to=link, frame_from=self.base_link), dtype=np.float64)


class OffsetRobot:
    """A ``Robot`` whose joints read offset from its encoders and whose joint origins sit off the nominal
    model: every FK adds ``joint_offsets_rad`` to the named joints first (``fk(q) = robot.fk(q + offsets)``)
    and moves the named joints' origins by ``origin_offsets_m``, as a rig's hand-eye calibration with the
    arm's kinematics found them (``calib.handeye.KINEMATIC``). Everything else is the robot's (the
    Jacobians at the offset joints of the nominal model: first order).

    Args:
        robot: the nominal robot.
        joint_offsets_rad: joint name -> offset (rad, or m for a prismatic joint).
        origin_offsets_m: joint name -> (3,) translation of its origin (m, the origin's parent frame).
    """

    def __init__(self, robot: Robot, joint_offsets_rad: dict[str, float] | None = None,
                 origin_offsets_m: dict[str, tuple[float, float, float]] | None = None):
        joint_offsets_rad, origin_offsets_m = dict(joint_offsets_rad or {}), dict(origin_offsets_m or {})
        unknown = sorted((set(joint_offsets_rad) | set(origin_offsets_m)) - set(robot.joints))
        if unknown:
            raise ValueError(f"not joints of {robot.path.name}: {', '.join(unknown)}")
        bad = [k for k, v in origin_offsets_m.items() if np.shape(v) != (3,)]
        if bad:
            raise ValueError(f"origin offsets need 3 numbers (x y z, m): {', '.join(sorted(bad))}")
        self._robot = robot
        self.joint_offsets_rad = joint_offsets_rad
        self.origin_offsets_m = {k: tuple(float(x) for x in v) for k, v in origin_offsets_m.items()}

    def __getattr__(self, name):
        return getattr(self._robot, name)

    @property
    def nominal(self) -> Robot:
        """The nominal robot (its URDF's model, without the offsets)."""
        return self._robot

    def _offset(self, q: np.ndarray, link: str) -> np.ndarray:
        names = self._robot.joint_names(link)
        return np.asarray(q, dtype=np.float64) + np.array([self.joint_offsets_rad.get(n, 0.0) for n in names])

    def _origins(self, link: str) -> np.ndarray | None:
        if not self.origin_offsets_m:
            return None
        return np.array([self.origin_offsets_m.get(j.name, (0.0, 0.0, 0.0)) for j in self._robot.chain(link)],
                        dtype=np.float64).reshape(-1, 3)

    def fk(self, q: np.ndarray, link: str) -> np.ndarray:
        """``Robot.fk`` at the offset joints, through the moved origins."""
        o = self._origins(link)
        if o is None:
            return self._robot.fk(self._offset(q, link), link)
        q = np.asarray(q, dtype=np.float64)
        batch = q.shape[:-1]
        flat = self._offset(q, link).reshape(int(np.prod(batch, dtype=int)), q.shape[-1])   # (B, n), n may be 0
        return self._robot.fk_with_origin_offsets(flat, link, o).reshape(batch + (4, 4))

    def body_jacobian(self, q: np.ndarray, link: str) -> np.ndarray:
        """``Robot.body_jacobian`` at the offset joints."""
        return self._robot.body_jacobian(self._offset(q, link), link)

    def origin_jacobian(self, q: np.ndarray, link: str) -> np.ndarray:
        """``Robot.origin_jacobian`` at the offset joints."""
        return self._robot.origin_jacobian(self._offset(q, link), link)

    def fk_reference(self, q: np.ndarray, link: str) -> np.ndarray:
        """``Robot.fk_reference`` at the offset joints (through the moved origins: this class's numpy FK)."""
        if self._origins(link) is None:
            return self._robot.fk_reference(self._offset(q, link), link)
        return self.fk(np.asarray(q, dtype=np.float64)[None], link)[0]


def _joint_motion(joint: JointInfo, q: np.ndarray) -> np.ndarray:
    """(B, 4, 4) the motion of a movable joint at positions ``q`` (B,): a rotation about its axis, or a
    translation along it (prismatic)."""
    M = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    if joint.type == "prismatic":
        M[:, :3, 3] = q[:, None] * joint.axis
    else:
        M[:, :3, :3] = _rotation_about(joint.axis, q)
    return M


def _rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(B, 3, 3) rotations by ``angle`` (B,) about the unit ``axis`` (3,) (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


@functools.lru_cache(maxsize=8)
def load_robot(spec: str = "builtin:franka_panda", base_dir: str | None = None) -> Robot:
    """Load (and cache) a robot from a rig file's ``robot.urdf`` value."""
    try:
        path = resolve_urdf(spec, base_dir=base_dir)
    except ValueError as exc:
        raise InputError(str(exc), key="robot.urdf") from None
    return Robot(path)


def dh_modified_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig's modified-DH link transform ``RotX(alpha) TransX(a) RotZ(theta) TransZ(d)``."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -d * sa],
                     [st * sa, ct * sa, ca, d * ca],
                     [0.0, 0.0, 0.0, 1.0]])


# Franka's published modified-DH parameters (a, d, alpha) for joints 1..7 and the flange.
FRANKA_DH = ((0.0, 0.333, 0.0), (0.0, 0.0, -np.pi / 2), (0.0, 0.316, np.pi / 2), (0.0825, 0.0, np.pi / 2),
             (-0.0825, 0.384, -np.pi / 2), (0.0, 0.0, np.pi / 2), (0.088, 0.0, np.pi / 2), (0.0, 0.107, 0.0))


def franka_fk_dh(q: np.ndarray) -> np.ndarray:
    """T_link0_link8 of the Franka Panda straight from the DH table (an independent reference).

    Args:
        q: (7,) joint positions.
    """
    T = np.eye(4)
    for (a, d, alpha), theta in zip(FRANKA_DH, list(np.asarray(q, dtype=np.float64)) + [0.0]):
        T = T @ dh_modified_transform(a, d, alpha, theta)
    return T
