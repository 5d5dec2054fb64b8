"""``anyview rig export``: write a rig's cameras in the formats other tools read.

Formats (one file set per camera in an output folder):

- ``opencv``: ``DIR/<camera>.yaml``, an OpenCV ``cv2.FileStorage`` YAML file with ``image_width``,
  ``image_height``, ``camera_name``, ``camera_model``, ``camera_matrix``, ``distortion_coefficients``
  and the stored pose as a 4x4 matrix named with its frame pair (``T_world_cam``, or ``mount`` +
  ``T_link_cam``). OpenCV's own conventions: nothing is converted.
- ``ros``: ``DIR/<camera>.yaml``, a ``sensor_msgs/CameraInfo`` calibration file in the
  ``camera_calibration_parsers`` layout. ROS uses OpenCV's pixel convention and camera frame (its
  ``*_optical_frame``), so K is unchanged; CameraInfo has no pose (that is TF's job).
- ``colmap``: ``DIR/cameras.txt``, ``images.txt`` (and the ``rigs.txt``, ``frames.txt``,
  ``points3D.txt`` of COLMAP >= 3.12), written by pycolmap. COLMAP puts the centre of the top-left
  pixel at (0.5, 0.5), so its principal point is OpenCV's + 0.5, and its image poses are
  ``cam_from_world`` (world to camera) with the quaternion scalar first (``qw qx qy qz``). Only fixed
  cameras have an image (a pose); mounted ones move with the robot and intrinsics-only ones have no
  pose, so they appear in ``cameras.txt`` only.
- ``kalibr``: ``DIR/camchain.yaml``, a Kalibr camera chain: ``cam0``, ``cam1``, ... in rig order, with
  ``T_cn_cnm1`` (maps points in camera n-1 to camera n) where the two are rigidly related.

Every conversion to another tool's convention lives in one named function below
(``colmap_principal_point_from_opencv``, ``colmap_qwxyz_t_from_T_world_cam``, ``kalibr_T_cn_cnm1``,
...). All files of an export are generated before the first one is written (a camera a format
cannot hold fails the whole export), and each is written atomically. The rig is never modified.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

import numpy as np
import yaml

from rigtools.camera import Camera
from rigtools.errors import InputError
from rigtools.io import check_output, write_text_atomic
from rigtools.rig import SAFE_NAME, Rig, RigCamera, load_rig
from rigtools.se3 import compose, invert, make_transform, matrix_from_qxyzw, qwxyz_from_qxyzw, \
    qxyzw_from_matrix, qxyzw_from_qwxyz

ExportFormat = Literal["opencv", "ros", "colmap", "kalibr"]
EXPORT_FORMATS: tuple[str, ...] = ("opencv", "ros", "colmap", "kalibr")

# COLMAP: the centre of the top-left pixel is (0.5, 0.5); OpenCV (and this toolkit): (0, 0).
COLMAP_PIXEL_OFFSET_PX = 0.5

_FRAME_NOTE = ("T_a_b maps points in frame b to frame a (p_a = T_a_b @ p_b); camera frame: OpenCV "
               "(x right, y down, z forward); world: the robot base frame; metres.")


@dataclass(frozen=True)
class ExportFiles:
    """An export before it is written.

    Attributes:
        files: file name inside the output folder -> complete text, in writing order.
        notes: one line per thing the format could not hold (e.g. a mounted camera's pose).
    """

    files: dict[str, str]
    notes: tuple[str, ...] = ()


def _problem(rig: Rig, name: str, message: str, key: str | None = "dist") -> InputError:
    return InputError(message, source=rig.source, camera=name, key=key)


def _check_name(rig: Rig, name: str) -> None:
    """Camera names become file names, ROS topics and COLMAP image names: keep them plain."""
    if not SAFE_NAME.fullmatch(name):
        raise _problem(rig, name, "the name cannot be exported (it becomes a file name and a topic): use "
                       "letters, digits, '_', '-' and '.', not starting with '.' or '-'", key=None)


def _describe_pose(rc: RigCamera) -> str:
    if rc.is_mounted:
        return f"mounted on {rc.mount} (T_link_cam)"
    if rc.T_world_cam is not None:
        return "fixed (T_world_cam)"
    return "intrinsics only (no pose)"


# ---- OpenCV FileStorage ------------------------------------------------------------------------

def opencv_file_text(rc: RigCamera) -> str:
    """The ``cv2.FileStorage`` YAML text of one camera (OpenCV conventions, nothing converted)."""
    import cv2

    cam = rc.camera
    fs = cv2.FileStorage(f"{rc.name}.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
                         | cv2.FILE_STORAGE_FORMAT_YAML)
    fs.writeComment(f"camera '{rc.name}' exported by anyview rig export. Pixels: the centre of the top-left "
                    "pixel is (0, 0) (OpenCV's K).")
    fs.write("camera_name", rc.name)
    fs.write("image_width", int(cam.width))
    fs.write("image_height", int(cam.height))
    if cam.model == "fisheye":
        fs.writeComment("camera_model fisheye: cv2.fisheye's equidistant (Kannala-Brandt) model; use the "
                        "cv2.fisheye.* functions with distortion_coefficients = (k1, k2, k3, k4).")
    elif cam.model == "opencv":
        fs.writeComment("camera_model opencv: cv2.projectPoints' model; distortion_coefficients in OpenCV's "
                        "order (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]]).")
    else:
        fs.writeComment("camera_model pinhole: no distortion (distortion_coefficients are zeros).")
    fs.write("camera_model", cam.model)
    fs.write("camera_matrix", np.array(cam.K, dtype=np.float64))
    dist = np.zeros(5) if cam.model == "pinhole" else np.array(cam.dist, dtype=np.float64)
    fs.write("distortion_coefficients", dist.reshape(1, -1))
    if rc.has_pose:
        fs.writeComment(_FRAME_NOTE)
    if rc.is_mounted:
        fs.writeComment(f"mounted camera: T_world_cam = T_world_link(joints) @ T_link_cam, link = {rc.mount}.")
        fs.write("mount", rc.mount)
        fs.write("T_link_cam", np.array(rc.T_link_cam, dtype=np.float64))
    elif rc.T_world_cam is not None:
        fs.write("T_world_cam", np.array(rc.T_world_cam, dtype=np.float64))
    else:
        fs.writeComment("no pose: this camera has intrinsics only (run anyview calib handeye).")
    return fs.releaseAndGetString()


def export_opencv(rig: Rig) -> ExportFiles:
    """``<camera>.yaml`` per camera, in OpenCV FileStorage YAML."""
    files = {}
    for name, rc in rig.cameras.items():
        _check_name(rig, name)
        files[f"{name}.yaml"] = opencv_file_text(rc)
    return ExportFiles(files=files)


# ---- ROS CameraInfo ----------------------------------------------------------------------------

def ros_distortion(camera: Camera, *, rig: Rig, name: str) -> tuple[str, list[float]]:
    """``(distortion_model, D)`` of a CameraInfo for ``camera``.

    pinhole -> plumb_bob zeros; opencv 5 -> plumb_bob; opencv 4 -> plumb_bob with k3 = 0 appended
    (the same lens); opencv 8 -> rational_polynomial; fisheye -> equidistant (k1..k4). OpenCV's 12 and
    14 coefficient models (thin prism, tilted sensor) have no CameraInfo model: InputError.
    """
    d = [float(v) for v in camera.dist]
    if camera.model == "pinhole":
        return "plumb_bob", [0.0] * 5
    if camera.model == "fisheye":
        return "equidistant", d
    if len(d) == 4:
        return "plumb_bob", d + [0.0]
    if len(d) == 5:
        return "plumb_bob", d
    if len(d) == 8:
        return "rational_polynomial", d
    raise _problem(rig, name, f"ROS CameraInfo cannot hold OpenCV's {len(d)}-coefficient model (thin-prism"
                   f"{'/tilt' if len(d) == 14 else ''} terms): its models are plumb_bob (5), rational_polynomial "
                   "(8) and equidistant; recalibrate with 8 or fewer coefficients")


def ros_camera_info(rc: RigCamera, *, rig: Rig) -> dict:
    """The CameraInfo mapping (camera_calibration_parsers YAML keys) of one camera."""
    cam = rc.camera
    model, D = ros_distortion(cam, rig=rig, name=rc.name)
    K = np.array(cam.K, dtype=np.float64)
    P = np.concatenate([K, np.zeros((3, 1))], axis=1)  # monocular, unrectified: P = [K | 0]

    def mat(a: np.ndarray) -> dict:
        a = np.atleast_2d(np.asarray(a, dtype=np.float64))
        return {"rows": int(a.shape[0]), "cols": int(a.shape[1]), "data": [float(v) for v in a.reshape(-1)]}

    return {"image_width": int(cam.width), "image_height": int(cam.height), "camera_name": rc.name,
            "camera_matrix": mat(K), "distortion_model": model, "distortion_coefficients": mat(np.array(D)),
            "rectification_matrix": mat(np.eye(3)), "projection_matrix": mat(P)}


def _ros_pose_comment(rc: RigCamera) -> list[str]:
    if not rc.has_pose:
        return ["# No pose: this camera has intrinsics only."]
    parent = rc.mount if rc.is_mounted else "world"
    T = rc.T_parent_cam
    x, y, z = (float(v) for v in T[:3, 3])
    qx, qy, qz, qw = (float(v) for v in qxyzw_from_matrix(T[:3, :3]))
    key = "T_link_cam" if rc.is_mounted else "T_world_cam"
    return [f"# CameraInfo holds no pose. This camera's {key} (parent {parent}"
            f"{', the robot base frame' if parent == 'world' else ''}; child: the camera's optical frame, "
            "x right, y down, z forward) as a static TF:",
            f"#   ros2 run tf2_ros static_transform_publisher --x {x!r} --y {y!r} --z {z!r} --qx {qx!r} "
            f"--qy {qy!r} --qz {qz!r} --qw {qw!r} --frame-id {parent} --child-frame-id {rc.name}_optical_frame"]


def export_ros(rig: Rig) -> ExportFiles:
    """``<camera>.yaml`` per camera, in the ROS CameraInfo calibration YAML layout."""
    files = {}
    for name, rc in rig.cameras.items():
        _check_name(rig, name)
        head = [f"# ROS sensor_msgs/CameraInfo for camera '{name}' (camera_calibration_parsers YAML), exported "
                "by anyview rig export. Pixels: OpenCV's (centre of the top-left pixel at (0, 0))."]
        body = yaml.safe_dump(ros_camera_info(rc, rig=rig), sort_keys=False, default_flow_style=None, width=1000)
        files[f"{name}.yaml"] = "\n".join(head + _ros_pose_comment(rc)) + "\n" + body
    return ExportFiles(files=files)


# ---- COLMAP --------------------------------------------------------------------------------------

def colmap_principal_point_from_opencv(cx: float, cy: float) -> tuple[float, float]:
    """OpenCV principal point (top-left pixel centre at (0, 0)) -> COLMAP's (centre at (0.5, 0.5))."""
    return float(cx) + COLMAP_PIXEL_OFFSET_PX, float(cy) + COLMAP_PIXEL_OFFSET_PX


def opencv_principal_point_from_colmap(cx: float, cy: float) -> tuple[float, float]:
    """Inverse of ``colmap_principal_point_from_opencv``."""
    return float(cx) - COLMAP_PIXEL_OFFSET_PX, float(cy) - COLMAP_PIXEL_OFFSET_PX


def colmap_camera_params(camera: Camera, *, rig: Rig, name: str) -> tuple[str, list[float]]:
    """``(COLMAP model name, params)`` for ``camera``, with the principal point shifted to COLMAP's pixels.

    pinhole -> PINHOLE (fx fy cx cy); opencv with 4 or 5 coefficients and k3 = 0 -> OPENCV (fx fy cx cy
    k1 k2 p1 p2); opencv 5 with k3 != 0 or 8 -> FULL_OPENCV (... k1 k2 p1 p2 k3 k4 k5 k6, the rational
    model, missing terms 0); fisheye -> OPENCV_FISHEYE (... k1 k2 k3 k4). OpenCV's 12 and 14
    coefficient models have no COLMAP model: InputError.
    """
    cx, cy = colmap_principal_point_from_opencv(camera.cx, camera.cy)
    f = [camera.fx, camera.fy, cx, cy]
    d = [float(v) for v in camera.dist]
    if camera.model == "pinhole":
        return "PINHOLE", f
    if camera.model == "fisheye":
        return "OPENCV_FISHEYE", f + d
    if len(d) == 4 or (len(d) == 5 and d[4] == 0.0):
        return "OPENCV", f + d[:4]
    if len(d) in (5, 8):
        return "FULL_OPENCV", f + (d + [0.0] * 8)[:8]
    raise _problem(rig, name, f"COLMAP has no camera model for OpenCV's {len(d)}-coefficient model (thin-prism"
                   f"{'/tilt' if len(d) == 14 else ''} terms); FULL_OPENCV holds at most 8 coefficients")


def colmap_qwxyz_t_from_T_world_cam(T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's image pose from a camera pose: ``cam_from_world`` (world to camera), quaternion scalar first.

    Returns:
        qwxyz_cam_world: (4,) unit quaternion (w, x, y, z), w >= 0, of ``R_cam_world``.
        t_cam_world: (3,) translation of ``T_cam_world``: ``p_cam = R_cam_world @ p_world + t_cam_world``.
    """
    T_cam_world = invert(T_world_cam)
    t_cam_world = T_cam_world[:3, 3] + 0.0  # + 0.0: no "-0" in images.txt
    return qwxyz_from_qxyzw(qxyzw_from_matrix(T_cam_world[:3, :3])), t_cam_world


def T_world_cam_from_colmap_qwxyz_t(qwxyz_cam_world: np.ndarray, t_cam_world: np.ndarray) -> np.ndarray:
    """Inverse of ``colmap_qwxyz_t_from_T_world_cam``: a COLMAP image pose to ``T_world_cam`` (4, 4)."""
    R_cam_world = matrix_from_qxyzw(qxyzw_from_qwxyz(np.asarray(qwxyz_cam_world, dtype=np.float64)))
    return invert(make_transform(R_cam_world, t_cam_world))


def colmap_reconstruction(rig: Rig) -> tuple["object", list[str]]:
    """A ``pycolmap.Reconstruction`` with every camera (ids 1..N in rig order) and one image per fixed camera.

    Image ``i`` (named after its camera) has camera ``i``, a trivial rig and frame ``i``, and pose
    ``cam_from_world``. Returns the reconstruction and the notes about cameras written without an image.
    """
    import pycolmap

    rec = pycolmap.Reconstruction()
    notes = []
    for camera_id, (name, rc) in enumerate(rig.cameras.items(), start=1):
        _check_name(rig, name)
        model, params = colmap_camera_params(rc.camera, rig=rig, name=name)
        cam = pycolmap.Camera(camera_id=camera_id, model=model, width=int(rc.camera.width),
                              height=int(rc.camera.height), params=params)
        rec.add_camera_with_trivial_rig(cam)
        if rc.T_world_cam is not None:
            qwxyz, t = colmap_qwxyz_t_from_T_world_cam(rc.T_world_cam)
            cam_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(qxyzw_from_qwxyz(qwxyz)), t)
            image = pycolmap.Image(name=name, camera_id=camera_id, image_id=camera_id)
            rec.add_image_with_trivial_frame(image, cam_from_world)
        elif rc.is_mounted:
            notes.append(f"camera '{name}' is mounted on {rc.mount}: its pose depends on the joints, so COLMAP gets "
                         "its camera only (cameras.txt), no image pose")
        else:
            notes.append(f"camera '{name}' has intrinsics only: COLMAP gets its camera only (cameras.txt)")
    return rec, notes


def export_colmap(rig: Rig) -> ExportFiles:
    """COLMAP's text model (cameras.txt, images.txt, ...), written by pycolmap."""
    rec, notes = colmap_reconstruction(rig)
    with tempfile.TemporaryDirectory(prefix="anyview-colmap-") as tmp:
        rec.write_text(tmp)
        order = ["cameras.txt", "images.txt"]
        names = order + sorted(p.name for p in Path(tmp).iterdir() if p.name not in order)
        files = {n: (Path(tmp) / n).read_text() for n in names if (Path(tmp) / n).is_file()}
    return ExportFiles(files=files, notes=tuple(notes))


# ---- Kalibr --------------------------------------------------------------------------------------

def kalibr_distortion(camera: Camera, *, rig: Rig, name: str) -> tuple[str, list[float]]:
    """``(distortion_model, distortion_coeffs)`` of a Kalibr pinhole camera.

    opencv with 4, or 5 with k3 = 0 -> radtan (k1, k2, p1, p2 = Kalibr's k1, k2, r1, r2); fisheye ->
    equidistant (k1..k4); pinhole -> radtan zeros. Kalibr's radtan has no k3 nor rational terms:
    anything else is an InputError.
    """
    d = [float(v) for v in camera.dist]
    if camera.model == "pinhole":
        return "radtan", [0.0] * 4
    if camera.model == "fisheye":
        return "equidistant", d
    if len(d) == 4 or (len(d) == 5 and d[4] == 0.0):
        return "radtan", d[:4]
    what = f"k3 = {d[4]:g}" if len(d) == 5 else f"{len(d)} coefficients"
    raise _problem(rig, name, f"Kalibr's radtan model is (k1, k2, p1, p2) only, it has no k3 or rational/thin-prism "
                   f"terms, and this camera has {what}; recalibrate with 4 coefficients (or k3 fixed to 0)")


def kalibr_T_cn_cnm1(T_x_cnm1: np.ndarray, T_x_cn: np.ndarray) -> np.ndarray:
    """Kalibr's ``T_cn_cnm1`` (maps points in camera n-1 to camera n) from both poses in a common frame x."""
    return compose(invert(T_x_cn), T_x_cnm1)


def _rigid_parent(rc: RigCamera) -> tuple[str, np.ndarray] | None:
    """(parent frame, T_parent_cam) where the camera is rigidly attached; None for intrinsics only."""
    if rc.is_mounted:
        return rc.mount, rc.T_link_cam
    if rc.T_world_cam is not None:
        return "world", rc.T_world_cam
    return None


def export_kalibr(rig: Rig) -> ExportFiles:
    """``camchain.yaml``: cam0, cam1, ... in rig order, with T_cn_cnm1 where the two cameras are rigid.

    Camera n-1 and n are rigidly related when both are fixed (through ``world``) or both are mounted
    on the same link (through that link); otherwise (a fixed and a mounted camera move relative to
    each other, or a camera has no pose) camera n gets no ``T_cn_cnm1`` and a note says so.
    """
    names = list(rig.cameras)
    lines = ["# Kalibr camera chain exported by anyview rig export: camN is the N-th camera of the rig, "
             "pinhole projection.",
             "# T_cn_cnm1 maps points in camera n-1 to camera n (Kalibr's convention), metres."]
    notes = []
    for n, name in enumerate(names):
        rc = rig.cameras[name]
        _check_name(rig, name)
        cam = rc.camera
        model, coeffs = kalibr_distortion(cam, rig=rig, name=name)
        block: dict = {}
        comment = [f"  # rig camera '{name}': {_describe_pose(rc)}"]
        if n > 0:
            prev = rig.cameras[names[n - 1]]
            a, b = _rigid_parent(prev), _rigid_parent(rc)
            if a is not None and b is not None and a[0] == b[0]:
                T = kalibr_T_cn_cnm1(a[1], b[1])
                frame = f"T_{a[0]}_cam" if a[0] == "world" else f"T_link_cam (link {a[0]})"
                comment.append(f"  # T_cn_cnm1 = T_cam{n}_cam{n - 1} = T_{name}_{prev.name} = inv({frame} of "
                               f"'{name}') @ {frame} of '{prev.name}'")
                block["T_cn_cnm1"] = [[float(v) for v in row] for row in T]
            else:
                if a is None or b is None:
                    why = f"'{prev.name if a is None else name}' has no pose"
                else:
                    why = (f"'{prev.name}' is {_describe_pose(prev)} and '{name}' is {_describe_pose(rc)}: they "
                           "move relative to each other")
                comment.append(f"  # no T_cn_cnm1: {why}")
                notes.append(f"kalibr: cam{n} ('{name}') has no T_cn_cnm1 to cam{n - 1} ('{prev.name}'): {why}")
        block.update({"camera_model": "pinhole",
                      "intrinsics": [cam.fx, cam.fy, cam.cx, cam.cy],
                      "distortion_model": model,
                      "distortion_coeffs": coeffs,
                      "resolution": [int(cam.width), int(cam.height)],
                      "rostopic": f"/{name}/image_raw"})
        body = yaml.safe_dump(block, sort_keys=False, default_flow_style=None, width=1000)
        lines.append(f"cam{n}:")
        lines.extend(comment)
        lines.extend("  " + line for line in body.splitlines())
    return ExportFiles(files={"camchain.yaml": "\n".join(lines) + "\n"}, notes=tuple(notes))


# ---- writing -------------------------------------------------------------------------------------

EXPORTERS: dict[str, Callable[[Rig], ExportFiles]] = {
    "opencv": export_opencv, "ros": export_ros, "colmap": export_colmap, "kalibr": export_kalibr}


def write_export(export: ExportFiles, out_dir: str | Path, *, inputs: tuple[str | Path, ...] = ()) -> list[Path]:
    """Write an export's files into ``out_dir`` (created if missing), each atomically.

    Raises:
        InputError: ``out_dir`` is an existing file, or an output would overwrite one of ``inputs``
            or is a folder. Checked for every file before the first is written.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a folder; --out needs a folder for the exported files", source=out_dir)
    paths = [check_output(out_dir / name, *inputs, parent_must_exist=False) for name in export.files]
    out_dir.mkdir(parents=True, exist_ok=True)
    for path, text in zip(paths, export.files.values()):
        write_text_atomic(path, text)
    return paths


def kinematic_offsets_note(rig: Rig) -> str | None:
    """The note for a rig whose robot carries joint or link offsets (a hand-eye calibration's kinematic
    fit) and has mounted cameras: every format writes T_link_cam for the nominal arm, and no static
    transform can hold an offset whose effect depends on the configuration. None otherwise."""
    offsets = {k: v for k, v in (("robot.joint_offsets_rad", rig.joint_offsets_rad),
                                 ("robot.origin_offsets_m", rig.origin_offsets_m)) if v}
    mounted = [n for n, rc in rig.cameras.items() if rc.is_mounted]
    if not offsets or not mounted:
        return None
    given = "; ".join(f"{k}: " + ", ".join(f"{j} {np.round(np.asarray(x, float), 6).tolist()}" for j, x in v.items())
                      for k, v in offsets.items())
    return (f"the robot carries kinematic offsets ({given}) that {', '.join(mounted)} were calibrated through; no "
            "format holds them: a tool placing these cameras through the nominal arm puts them off by the offsets' "
            "effect (apply the offsets to the joint readings, or use this toolkit's rig file)")


def export_rig(rig: Rig, *, fmt: ExportFormat, out_dir: str | Path, notes: list[str] | None = None) -> list[Path]:
    """Write ``rig``'s cameras in format ``fmt`` into ``out_dir``.

    Args:
        rig: the rig (not modified).
        fmt: ``opencv`` | ``ros`` | ``colmap`` | ``kalibr``.
        out_dir: output folder, created if missing; existing files of the same names are replaced.
        notes: if given, receives one line per thing the format could not hold.

    Returns:
        The written paths.

    Raises:
        InputError: a camera the format cannot represent (naming the camera), or a bad ``out_dir``.
            Nothing is written then.
    """
    if fmt not in EXPORTERS:
        raise InputError(f"unknown export format {fmt!r} (known: {', '.join(EXPORT_FORMATS)})")
    kinematics = [n for n in (kinematic_offsets_note(rig),) if n]
    export = EXPORTERS[fmt](rig)
    inputs = (rig.source,) if rig.source is not None else ()
    paths = write_export(export, out_dir, inputs=inputs)
    if notes is not None:
        notes.extend([*kinematics, *export.notes])
    return paths


# ---- command line --------------------------------------------------------------------------------

def cmd_export(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig)
    notes: list[str] = []
    paths = export_rig(rig, fmt=args.format, out_dir=args.out, notes=notes)
    for note in notes:
        print(f"note: {note}")
    print(f"wrote {args.format} export of {len(rig.cameras)} camera(s) ({', '.join(rig.cameras)}) to {args.out}: "
          f"{', '.join(p.name for p in paths)}")
    return 0


def register(cli) -> None:
    """Add ``anyview rig export``."""
    from rigtools.commands import GROUP_HELP  # calib registers before rigtools: give the group its help

    p = cli.command("export", group="rig", group_help=GROUP_HELP, handler=cmd_export,
                    help="Write a rig's cameras for other tools: OpenCV FileStorage YAML, ROS CameraInfo YAML, "
                         "a COLMAP text model, or a Kalibr camchain.",
                    example="anyview rig export --rig rig.yaml --format colmap --out colmap_model/")
    p.add_argument("--rig", required=True, help="rig file (YAML)")
    p.add_argument("--format", required=True, choices=EXPORT_FORMATS,
                   help="opencv: DIR/<camera>.yaml (cv2.FileStorage); ros: DIR/<camera>.yaml (CameraInfo); colmap: "
                        "DIR/cameras.txt, images.txt, ...; kalibr: DIR/camchain.yaml")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
