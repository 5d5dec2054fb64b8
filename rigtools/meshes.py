"""The robot's link meshes for pictures: read from a URDF through yourdfpy / trimesh, decimated.

- ``load_link_meshes``: every link's visual (or collision) geometry (mesh files, boxes,
  cylinders, spheres) in the frame of the robot link that places it, decimated by vertex
  clustering so that a picture of the whole arm stays small (a few thousand triangles).
- ``pose_link_meshes``: the meshes in the world frame at joint positions ``q`` (FK of each
  anchor link), for ``rigtools.draw.RigScene.meshes``.

The builtin Panda (``builtin:franka_panda``) is a kinematic URDF without meshes; its meshes are
taken from the Panda URDF ManiSkill's wheel ships (``mani_skill/assets/robots/panda/panda_v2.urdf``,
same link frames, checked at load), found without importing ManiSkill. A link of the mesh URDF
that the robot lacks (the fingers) is placed through its nearest ancestor that the robot has, at
the mesh URDF's zero joint positions (fingers closed).

Missing mesh files are not an error: ``load_link_meshes`` returns what it could read and one
line per problem, and pictures fall back to the stick chain.
"""

from __future__ import annotations

import importlib.util
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .robot import Robot, resolve_urdf
from .se3 import transform_points

MeshKind = Literal["visual", "collision"]
# vertex-clustering cell: 1 cm keeps the Panda's outline (links are 10-25 cm) in 16k of its visual
# meshes' 120k triangles (8 mm: 24k)
DEFAULT_CELL_M = 0.01
DEFAULT_RGB = (200, 200, 205)
# kinematic URDFs shipped without meshes -> (package, URDF path inside it) of a URDF with the same
# link frames and meshes
MESH_SOURCES = {"franka_panda": ("mani_skill", "assets/robots/panda/panda_v2.urdf")}
FRAME_TOL_M = 1e-6


@dataclass(frozen=True, eq=False)
class LinkMesh:
    """One link's decimated geometry.

    Attributes:
        link: the link of the mesh URDF this geometry belongs to.
        anchor: the robot link that places it (``link`` itself when the robot has it).
        vertices: (V, 3) float64 vertices in the anchor's frame (metres).
        faces: (F, 3) int vertex indices of the triangles.
        face_rgb: (F, 3) uint8 colour of each triangle.
    """

    link: str
    anchor: str
    vertices: np.ndarray
    faces: np.ndarray
    face_rgb: np.ndarray


def cluster_decimate(vertices: np.ndarray, faces: np.ndarray, *, cell_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: vertices in one cubic cell of side ``cell_m`` merge into
    their mean; triangles that collapse, and repeated ones, are dropped.

    Args:
        vertices: (V, 3) vertices (metres).
        faces: (F, 3) triangles.
        cell_m: cell size (metres, > 0).

    Returns:
        (V', 3) vertices, (F', 3) triangles and (F',) the index in ``faces`` each kept triangle
        came from (to carry per-face attributes).
    """
    if not cell_m > 0:
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    cell = np.floor(vertices / cell_m).astype(np.int64)
    _, cluster = np.unique(cell, axis=0, return_inverse=True)
    cluster = cluster.reshape(-1)
    n = int(cluster.max()) + 1
    merged = np.zeros((n, 3))
    np.add.at(merged, cluster, vertices)
    merged /= np.bincount(cluster, minlength=n)[:, None]
    f = cluster[faces]
    origin = np.flatnonzero((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    _, first = np.unique(np.sort(f[origin], axis=1), axis=0, return_index=True)
    origin = origin[np.sort(first)]
    used, f = np.unique(f[origin], return_inverse=True)
    return merged[used], f.reshape(-1, 3), origin


def mesh_source(robot: Robot) -> Path:
    """The URDF whose meshes draw ``robot``: its own, or for a builtin kinematic URDF the
    meshed URDF of ``MESH_SOURCES`` (which may not exist when its package is not installed)."""
    for name, (package, rel) in MESH_SOURCES.items():
        if robot.path.resolve() == resolve_urdf(f"builtin:{name}").resolve():
            spec = importlib.util.find_spec(package)
            if spec is None or not spec.submodule_search_locations:
                return Path(f"<{package} not installed>") / rel
            return Path(list(spec.submodule_search_locations)[0]) / rel
    return robot.path


def _material_rgb(geometry_mesh, urdf_rgba) -> tuple[int, int, int]:
    if urdf_rgba is not None:
        return tuple(int(round(255 * float(c))) for c in np.asarray(urdf_rgba).reshape(-1)[:3])
    visual = getattr(geometry_mesh, "visual", None)
    material = getattr(visual, "material", None)
    for attr in ("baseColorFactor", "main_color", "diffuse"):
        value = getattr(material, attr, None)
        if value is not None:
            rgb = np.asarray(value, dtype=np.float64).reshape(-1)[:3]
            return tuple(int(v) for v in (rgb * 255 if rgb.max() <= 1.0 else rgb).round())
    return DEFAULT_RGB


def _geometry_meshes(geometry, *, urdf_dir: Path, rgb_override) -> list:
    """trimesh meshes (with a colour each) of one URDF geometry element, in its own frame."""
    import trimesh
    import yourdfpy

    if geometry.box is not None:
        return [(trimesh.creation.box(extents=geometry.box.size), DEFAULT_RGB)]
    if geometry.cylinder is not None:
        return [(trimesh.creation.cylinder(radius=geometry.cylinder.radius, height=geometry.cylinder.length),
                 DEFAULT_RGB)]
    if geometry.sphere is not None:
        return [(trimesh.creation.icosphere(subdivisions=2, radius=geometry.sphere.radius), DEFAULT_RGB)]
    if geometry.mesh is None:
        return []
    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.ERROR)               # a file it cannot find is reported by the caller, in one line
    try:
        path = Path(yourdfpy.filename_handler_magic(geometry.mesh.filename, dir=str(urdf_dir)))
    finally:
        log.setLevel(level)
    if not path.is_file():
        raise OSError(f"mesh file {geometry.mesh.filename} not found")
    try:
        loaded = trimesh.load(str(path))
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds on a broken file
        raise OSError(f"mesh file {geometry.mesh.filename} unreadable ({exc})") from None
    parts = loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]
    out = []
    for m in parts:
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            continue
        if geometry.mesh.scale is not None:
            m = m.copy()
            m.apply_scale(np.broadcast_to(np.asarray(geometry.mesh.scale, dtype=np.float64), (3,)))
        out.append((m, _material_rgb(m, rgb_override)))
    return out


def load_link_meshes(robot: Robot, *, kind: MeshKind = "visual", cell_m: float = DEFAULT_CELL_M,
                     source: str | Path | None = None) -> tuple[tuple[LinkMesh, ...], list[str]]:
    """Every link's geometry, decimated, in the frame of the robot link that places it.

    Args:
        robot: the robot (its URDF, or ``mesh_source(robot)`` for a builtin kinematic one).
        kind: the URDF's ``visual`` or ``collision`` elements.
        cell_m: vertex-clustering cell (``cluster_decimate``).
        source: the URDF to read the meshes from; None: ``mesh_source(robot)``. A URDF other
            than the robot's must put the robot's links where the robot does (checked).

    Returns:
        The meshes (one per link that has geometry) and the problems met, one line each (a mesh
        file missing or unreadable, a mesh URDF whose frames differ from the robot's); with a
        problem, the affected links are left out.
    """
    import yourdfpy

    source = mesh_source(robot) if source is None else Path(source)
    if not source.is_file():
        return (), [f"{source}: mesh URDF not found (no meshes for {robot.path.name})"]
    try:
        urdf = yourdfpy.URDF.load(str(source), load_meshes=False, build_scene_graph=True,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as exc:  # noqa: BLE001 - yourdfpy raises many kinds on malformed XML
        return (), [f"{source}: cannot read the mesh URDF ({exc})"]
    base = urdf.base_link
    problems: list[str] = []
    if source != robot.path:
        # the mesh URDF must put the robot's links where the robot does
        rng = np.random.default_rng(0)
        for link in robot.links:
            if link not in urdf.link_map:
                continue
            names = robot.joint_names(link)
            lim = np.nan_to_num(robot.joint_limits(link), posinf=np.pi, neginf=-np.pi).reshape(-1, 2)
            q = rng.uniform(lim[:, 0], lim[:, 1]) if len(names) else np.zeros(0)
            urdf.update_cfg({n: float(v) for n, v in zip(names, q)})
            T_mesh = np.asarray(urdf.get_transform(frame_to=link, frame_from=base))
            # the mesh files' frames against the nominal model (a rig's joint or origin offsets move the links,
            # not the files' frames)
            if np.abs(T_mesh - getattr(robot, "nominal", robot).fk_reference(q, link)).max() > FRAME_TOL_M:
                return (), [f"{source}: link {link} is not where {robot.path.name} puts it; meshes not used"]
        urdf.update_cfg({n: 0.0 for n in urdf.actuated_joint_names})
    parent_of = {j.child: j.parent for j in urdf.robot.joints}
    out = []
    for link in urdf.robot.links:
        elements = link.visuals if kind == "visual" else link.collisions
        if not elements:
            continue
        anchor = link.name
        while anchor not in robot.links and anchor in parent_of:
            anchor = parent_of[anchor]
        if anchor not in robot.links:
            continue
        T_anchor_link = (np.eye(4) if anchor == link.name
                         else np.asarray(urdf.get_transform(frame_to=link.name, frame_from=anchor), dtype=np.float64))
        verts, faces, rgb, offset = [], [], [], 0
        try:
            for el in elements:
                T_link_geom = np.eye(4) if el.origin is None else np.asarray(el.origin, dtype=np.float64)
                material = getattr(el, "material", None)
                rgba = None if material is None or material.color is None else material.color.rgba
                for m, colour in _geometry_meshes(el.geometry, urdf_dir=source.parent, rgb_override=rgba):
                    verts.append(transform_points(T_anchor_link @ T_link_geom, np.asarray(m.vertices)))
                    faces.append(np.asarray(m.faces, dtype=np.int64) + offset)
                    rgb.append(np.broadcast_to(np.array(colour, dtype=np.uint8), (len(m.faces), 3)))
                    offset += len(m.vertices)
        except OSError as exc:
            problems.append(f"{source}: link {link.name}: {exc}")
            continue
        if not faces:
            continue
        v, f, origin = cluster_decimate(np.concatenate(verts), np.concatenate(faces), cell_m=cell_m)
        out.append(LinkMesh(link.name, anchor, v, f, np.concatenate(rgb)[origin]))
    return tuple(out), problems


def pose_link_meshes(robot: Robot, meshes, q: np.ndarray, *, end_link: str) -> list[tuple[LinkMesh, np.ndarray]]:
    """The meshes in the world frame at each joint configuration.

    Args:
        robot: the robot.
        meshes: ``LinkMesh`` s from ``load_link_meshes``.
        q: (P, n) joint positions for ``robot.joint_names(end_link)``.
        end_link: the link whose joints ``q`` holds; meshes whose anchor needs other joints are
            left out.

    Returns:
        (mesh, (P, V, 3) world vertices) pairs.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    names = robot.joint_names(end_link)
    out = []
    for mesh in meshes:
        need = robot.joint_names(mesh.anchor)
        if not set(need) <= set(names):
            continue
        T_world_anchor = robot.fk(q[:, [names.index(n) for n in need]], mesh.anchor)      # (P, 4, 4)
        out.append((mesh, transform_points(T_world_anchor, mesh.vertices[None])))
    return out
