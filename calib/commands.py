"""``anyview calib ...`` commands and ``anyview rig export``."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rigtools.errors import InputError
from rigtools.io import check_output
from rigtools.rig import Rig, RigCamera, check_camera_name, load_rig, save_rig

if TYPE_CHECKING:
    from rigtools.logs import JointTable, PoseTable

GROUP_HELP = "Calibration: camera intrinsics and hand-eye."


def _report_dir(args: argparse.Namespace, kind: str) -> Path:
    """``--report`` or ``OUT_<camera>_<kind>_report`` beside ``--out``. The camera's name names that
    folder, so it must be one folder name; the report's PNGs would be read as captures next time if
    written into the image folder itself (a subfolder is not read: ``calib.pipeline.list_images``)."""
    check_camera_name(args.camera, key="--camera")
    out = Path(args.out)
    report_dir = Path(args.report) if args.report else out.parent / f"{out.stem}_{args.camera}_{kind}_report"
    images = getattr(args, "images", None)
    if images is not None and Path(images).is_dir() and report_dir.resolve() == Path(images).resolve():
        raise InputError("the report would be written into the image folder (its figures would be read as "
                         "captures); choose another --report", source=report_dir)
    return report_dir

def _merge_covariance(old: dict | None, names: list[str], matrix: np.ndarray, *, replaces_dist: bool = False) -> dict:
    """A camera covariance with the block of ``names`` replaced by ``matrix``; the other
    parameters (e.g. the pose after an intrinsics recalibration) are kept, independent of it.
    ``replaces_dist``: every old ``dist*`` goes too (a new distortion vector may be shorter: an
    8-term model recalibrated with 5 terms keeps no dist5..dist7)."""
    def kept(n: str) -> bool:
        return n not in names and not (replaces_dist and n.startswith("dist"))
    keep = [] if not old else [n for n in old.get("names", []) if kept(n)]
    all_names = list(names) + keep
    M = np.zeros((len(all_names), len(all_names)))
    M[: len(names), : len(names)] = matrix
    if keep:
        idx = [list(old["names"]).index(n) for n in keep]
        M[len(names):, len(names):] = np.asarray(old["matrix"], dtype=np.float64)[np.ix_(idx, idx)]
    return {"names": all_names, "matrix": M.tolist()}


def _intrinsics_covariance(calibration) -> tuple[list[str], np.ndarray] | None:
    """(names, matrix) of the intrinsics block of a rig camera's covariance, or None."""
    cov = calibration.get("covariance") if isinstance(calibration, dict) else None
    if not isinstance(cov, dict) or "names" not in cov or "matrix" not in cov:
        return None
    names = [str(n) for n in cov["names"]]
    keep = [i for i, n in enumerate(names) if n in ("fx", "fy", "cx", "cy") or n.startswith("dist")]
    M = np.asarray(cov["matrix"], dtype=np.float64)
    if not keep or M.shape != (len(names), len(names)) or not np.isfinite(M).all():
        return None
    return [names[i] for i in keep], M[np.ix_(keep, keep)]


def _whole_procedure_folds(args: argparse.Namespace, config_cls) -> int:
    """``--whole-procedure-folds``, checked (0: off, else at least 3); not given: ``config_cls``'s default."""
    if args.whole_procedure_folds is None:
        return config_cls.whole_procedure_folds
    if args.whole_procedure_folds < 0 or 0 < args.whole_procedure_folds < 3:
        raise InputError(f"--whole-procedure-folds {args.whole_procedure_folds}: give 0 (off) or at least 3")
    return args.whole_procedure_folds


def _add_whole_procedure_option(p, what: str, default: str) -> None:
    p.add_argument("--whole-procedure-folds", type=int, default=None,
                   help=f"rerun the calibration from scratch without each of at most N groups of {what} (one each "
                        f"when there are at most N; default {default}; 0: off) and report the larger of that spread "
                        "and the model's std where they disagree beyond what the folds explain (costs about N "
                        "calibrations without diagnostics)")


def _intrinsics_lines(name: str, result) -> list[str]:
    """What ``calib intrinsics`` prints of a calibration (``calib.intrinsics.IntrinsicsResult``): the camera
    matrix with std, the distortion, the rms over the views and the image coverage."""
    s, c = result.std, result.camera
    return [f"camera '{name}' ({c.model}, {c.width}x{c.height}): fx {c.fx:.3f} +- {s['fx']:.3f}, "
            f"fy {c.fy:.3f} +- {s['fy']:.3f}, cx {c.cx:.3f} +- {s['cx']:.3f}, cy {c.cy:.3f} +- {s['cy']:.3f} px",
            f"distortion estimated: {', '.join(result.distortion_terms) or 'none'}; "
            f"dist = {np.round(c.dist, 6).tolist()}",
            f"rms {result.rms_px:.3f} px over {len(result.views_used)} views; coverage "
            f"{100 * result.coverage_fraction:.0f} % of the image"]


def cmd_intrinsics(args: argparse.Namespace) -> int:
    import sys
    from collections import Counter

    from .intrinsics import IntrinsicsConfig
    from .pipeline import calibrate_folder, calibration_block, list_images, read_gray
    from .report import write_intrinsics_report
    from .targets import load_target

    folds = _whole_procedure_folds(args, IntrinsicsConfig)
    target = load_target(args.target)
    # the camera calibrated here may hold a K of another resolution: it is what this run replaces
    rig = load_rig(args.rig, replacing=args.camera) if args.rig else None
    report_dir = _report_dir(args, "intrinsics")
    out = check_output(args.out, args.rig, args.target)
    if report_dir.exists() and not report_dir.is_dir():
        raise InputError("report path exists and is not a folder", source=report_dir)
    old = rig.cameras.get(args.camera) if rig else None
    if old is not None:
        h, w = read_gray(list_images(args.images)[0]).shape[:2]
        if (old.camera.width, old.camera.height) != (w, h):
            # another camera, or the same one in another mode: its pose and hand-eye were calibrated at the old size
            raise InputError(f"is {old.camera.width}x{old.camera.height} in the rig, the images are {w}x{h}: another "
                             "camera or another mode; name a new camera (--camera) or calibrate without --rig",
                             source=args.rig, camera=args.camera)
    result, missing = calibrate_folder(target, args.images,
                                       config=IntrinsicsConfig(model=args.model, whole_procedure_folds=folds),
                                       progress=not args.quiet, target_file=args.target)
    block = calibration_block(result, target=target, images=args.images, images_not_found=missing)
    old = rig.cameras.get(args.camera) if rig else None
    calibration = dict(old.calibration) if old else {}
    calibration["intrinsics"] = block
    calibration["covariance"] = _merge_covariance(calibration.get("covariance"), result.param_names,
                                                  result.covariance, replaces_dist=True)
    if old is not None:
        cam = RigCamera(args.camera, result.camera, T_world_cam=old.T_world_cam, mount=old.mount,
                        T_link_cam=old.T_link_cam, calibration=calibration)
        new_rig = rig.with_camera(cam)
    else:
        cam = RigCamera(args.camera, result.camera, calibration=calibration)
        new_rig = rig.with_camera(cam) if rig else Rig(cameras={args.camera: cam})
    report_dir.mkdir(parents=True, exist_ok=True)
    page = write_intrinsics_report(result, report_dir, camera_name=args.camera, images_not_found=missing)
    save_rig(new_rig, out)
    print("\n".join(_intrinsics_lines(args.camera, result)))
    if result.cross_validation:
        cv = result.cross_validation
        print(f"cross-validation diff (two halves of the views): median {cv['median_px']:.3f} px, "
              f"p95 {cv['p95_px']:.3f} px")
    methods = Counter(result.detection_methods.values())
    print(f"target found in {len(result.detection_methods)} of {len(result.detection_methods) + len(missing)} "
          f"images ({', '.join(f'{m} {n}' for m, n in sorted(methods.items()))})")
    for name, reason in sorted(missing.items()):
        print(f"no target: {name}: {reason}")
    for name, reason in sorted(result.views_rejected.items()):
        print(f"rejected: {name}: {reason}")
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out} and the report {page}")
    return 0


def cmd_target(args: argparse.Namespace) -> int:
    from rigtools.io import atomic_path

    from .printable import board_size_mm, caption, layout_page, parse_page, write_target_pdf
    from .targets import load_target

    target = load_target(args.target)
    out = check_output(args.out, args.target)
    page_mm = parse_page(args.page)
    layout = layout_page(board_size_mm(target), page_mm=page_mm, margin_mm=args.margin_mm, page_name=args.page,
                         source=args.target)
    with atomic_path(out) as tmp:
        write_target_pdf(target, tmp, layout=layout)
    pw, ph = layout.page_mm
    print(f"{caption(target)}")
    print(f"wrote {out}: page {pw:g} x {ph:g} mm{' (landscape)' if layout.landscape else ''}, margins "
          f">= {args.margin_mm:g} mm")
    return 0


def _register_target(cli) -> None:
    p = cli.command("target", group="calib", group_help=GROUP_HELP, handler=cmd_target,
                    help="Write a printable target (checkerboard, ChArUco, AprilGrid in Kalibr's layout) as a PDF at "
                         "exact scale, with a caption line giving its parameters; the page and margins are checked.",
                    example="anyview calib target --target aprilgrid.yaml --out board.pdf --page A3 --margin-mm 10")
    p.add_argument("--target", required=True, help="target file (Kalibr's YAML keys, or ChArUco)")
    p.add_argument("--out", required=True, help="output PDF")
    p.add_argument("--page", default="A4", help="A4 (default), A3, letter, or WxH in millimetres (e.g. 600x400); "
                   "turned to landscape when the board fits only that way")
    p.add_argument("--margin-mm", type=float, default=10.0, help="free margin on every side (default 10 mm)")


def register(cli) -> None:
    """Entry point of the ``anyview.commands`` group for the calib package."""
    from . import export, show
    export.register(cli)
    show.register(cli)
    p = cli.command("intrinsics", group="calib", group_help=GROUP_HELP, handler=cmd_intrinsics,
                    help="Calibrate a camera's intrinsics from images of a checkerboard, ChArUco board or "
                         "AprilGrid, with outlier rejection, distortion-model selection and uncertainty.",
                    example="anyview calib intrinsics --target aprilgrid.yaml --images shots/ --camera fixed "
                            "--out rig.yaml")
    p.add_argument("--target", required=True, help="target file (Kalibr's YAML keys, or ChArUco)")
    p.add_argument("--images", required=True, help="folder of images of the target")
    p.add_argument("--camera", required=True, help="camera name in the rig file")
    p.add_argument("--out", required=True, help="output rig file")
    p.add_argument("--rig", help="rig file to start from (the camera's pose and other cameras are kept)")
    p.add_argument("--model", choices=("opencv", "pinhole", "fisheye"), default="opencv",
                   help="camera model (default opencv; its distortion terms are selected from the data, from "
                        "k1 k2 up to OpenCV's rational k4-k6 and thin-prism s1-s4 terms for wide lenses: 5, 8 or 12 "
                        "coefficients in the rig file)")
    _add_whole_procedure_option(p, "images", "10")
    p.add_argument("--report", help="report folder (default: beside --out)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _register_handeye(cli)
    _register_target(cli)
    _register_plan(cli)
    _register_rig(cli)
    _register_session_from_bag(cli)


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEFAULT_LINK = "panda_link8"      # --link when not given: the Panda's flange
CLOCK_PROBE_S = 0.01              # the clock offset whose effect the moving-robot warning states


@dataclass(frozen=True, eq=False)
class _HandEyeRows:
    """What ``_handeye_rows`` read from --captures or --poses.

    Attributes:
        rows: (image, line, T_world_link, joint positions or None) per usable row.
        skipped: row or image -> why it was skipped.
        source: the file the rows came from.
        timed: whether images were matched to the log by time (a joint log as --captures, or
            --pose-format tum).
        timed_images: the image files matched by time (every one, used or not), else [].
        log: the joint log given as --captures, else None.
        t_robot_s: image -> its robot-clock time in ``log``'s reference, with ``log``.
        poses: the pose table of --poses (its numbers as written, for the units hint), else None.
    """

    rows: list
    skipped: dict[str, str]
    source: str
    timed: bool
    timed_images: list[str] = field(default_factory=list)
    log: JointTable | None = None
    t_robot_s: dict[str, float] = field(default_factory=dict)
    poses: PoseTable | None = None


def _timed_captures(args, robot, images: Path, skipped: dict[str, str]):
    """--captures as a joint log (column t, no column image): every image named by its timestamp
    (camera clock) gets the joints interpolated at ``t - --time-offset`` (robot clock).

    Returns (names, line numbers of the nearest rows, (M, n) joints, every image file, the log,
    the robot-clock time of each of names)."""
    from rigtools.logs import TIMESTAMP_NAME, joints_at, read_joint_log, relative_time_s

    log = read_joint_log(args.captures, joint_names=robot.joint_names(args.link),
                         limits=robot.joint_limits(args.link))
    files = sorted(p.name for p in images.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    for name in files:
        if not TIMESTAMP_NAME.fullmatch(Path(name).stem):
            raise InputError(f"image '{name}' is not named by its timestamp in seconds (e.g. 1712345678.123456.png), "
                             f"which a joint log as --captures (column t, no column image) needs", source=images / name)
    if not files:
        raise InputError("no images named by their timestamps (e.g. 1712345678.123456.png) for the joint log given "
                         "as --captures", source=images)
    t_robot = np.array([relative_time_s(Path(n).stem, log.t_ref_s) for n in files]) - args.time_offset
    inside = (t_robot >= log.t_s[0]) & (t_robot <= log.t_s[-1])
    for name, t in zip(np.array(files)[~inside], t_robot[~inside]):
        skipped[name] = f"outside the joint log's time span (robot clock {t + log.t_ref_s:.6f} s)"
    names = [n for n, ok in zip(files, inside) if ok]
    q = joints_at(log, t_robot[inside]) if names else np.zeros((0, len(log.joint_names)))
    nearest = np.abs(log.t_s[None, :] - t_robot[inside][:, None]).argmin(axis=1) if names else []
    return names, [int(log.rows[k]) for k in nearest], q, files, log, dict(zip(names, t_robot[inside]))


def _handeye_rows(args, rig, images: Path) -> _HandEyeRows:
    """The usable rows of --captures (through FK) or --poses, what was skipped and why, and how the
    images were paired (``_HandEyeRows``)."""
    from rigtools.logs import csv_header, read_joint_table, read_pose_table

    skipped: dict[str, str] = {}
    timed = bool(args.poses) and args.pose_format == "tum"
    timed_images, log, t_robot, table = [], None, {}, None
    if args.captures:
        robot = rig.robot()
        if args.link not in robot.links:
            raise InputError(f"link '{args.link}' is not in the robot {robot.path.name}", source=args.rig)
        header = csv_header(args.captures)
        timed = "image" not in header and "t" in header
        if timed:
            names, lines, q, timed_images, log, t_robot = _timed_captures(args, robot, images, skipped)
            same = "same joint positions as an earlier image (the robot stood still: one image per station kept)"
        else:
            table = read_joint_table(args.captures, joint_names=robot.joint_names(args.link), time_column=None,
                                     text_columns=("image",), limits=robot.joint_limits(args.link))
            names, lines, q = table.text["image"], [int(r) for r in table.rows], table.q
            same = "same joint positions as an earlier row (an image paired twice?)"
        keys = q
        joint_rows = list(q)
        poses = robot.fk(q, args.link) if len(q) else np.zeros((0, 4, 4))
        source = args.captures
    else:
        if rig.urdf is not None:
            robot = rig.robot()
            if args.link not in robot.links:
                raise InputError(f"link '{args.link}' is not in the robot {robot.path.name}", source=args.rig)
        listing = sorted(p.name for p in images.iterdir() if p.is_file()) if args.pose_format == "tum" else None
        timed_images = listing or []
        table = read_pose_table(args.poses, fmt=args.pose_format, euler=args.euler, units=args.units,
                                images=listing, max_dt_s=args.max_time_diff_s, time_offset_s=args.time_offset)
        names, lines, poses = table.images, [int(r) for r in table.rows], table.T_world_link
        keys = poses.reshape(len(poses), -1)
        joint_rows = [None] * len(poses)
        same = "same pose as an earlier row (an image paired twice?)"
        source = args.poses
    seen_names: dict[str, int] = {}
    seen_keys: list[np.ndarray] = []
    key_of: dict[str, np.ndarray] = {}
    rows = []
    for k, name in enumerate(names):
        where = f"line {lines[k]}: {name}"
        if name in seen_names:
            if np.max(np.abs(keys[k] - key_of[name])) >= 1e-9:
                # the same image under another pose: keeping either would be a guess
                raise InputError(f"line {lines[k]}: {name} is paired again, with other "
                                 f"{'joint positions' if joint_rows[k] is not None else 'pose values'} than on line "
                                 f"{seen_names[name]}: which row is the image's is not clear", source=source)
            skipped[where] = f"duplicate of line {seen_names[name]} (kept the first)"
            continue
        if any(np.max(np.abs(keys[k] - q)) < 1e-9 for q in seen_keys):
            skipped[where] = same
            continue
        seen_names[name] = lines[k]
        key_of[name] = keys[k]
        seen_keys.append(keys[k])
        if not (images / name).is_file():
            skipped[where] = "image file missing"
            continue
        rows.append((name, lines[k], poses[k], joint_rows[k]))
    if args.time_offset and not timed:
        raise InputError("--time-offset needs images matched by time: a joint log as --captures (column t, no column "
                         "image; images named by their timestamps) or --poses LOG.tum --pose-format tum; a captures "
                         "file with a column image pairs each image with its row", source=source)
    return _HandEyeRows(rows, skipped, source, timed, timed_images, log, t_robot, table)


def _radians_hint(args, table: PoseTable | None, names: list[str], *, min_rotation_deg: float) -> str:
    """The note a small-rotation refusal adds when --poses' angles were read in degrees (the xyzeuler
    default, or --units L,deg) but look like radians: every angle within +-2 pi and, read as radians,
    a motion ``check_motion`` accepts. Else ``""``.

    Args:
        args: the command's arguments (--pose-format, --euler, --units).
        table: the pose table read (``rigtools.logs.PoseTable``), or None.
        names: the images of the captures refused.
        min_rotation_deg: the rotation ``check_motion`` asked for.
    """
    from rigtools.logs import poses_from_values

    from .handeye import HandEyeError, check_motion

    if table is None or table.values is None or args.pose_format not in ("xyzeuler", "xyzrotvec"):
        return ""
    # the units parsed already (read_pose_table refuses bad ones): only the angle's default is needed
    length, angle = ([u.strip() for u in args.units.split(",")] if args.units
                     else ["m", "rad" if args.pose_format == "xyzrotvec" else "deg"])
    used = set(names)
    values = table.values[[i for i, n in enumerate(table.images) if n in used]]
    if angle != "deg" or not len(values) or np.abs(values[:, 3:6]).max() > 2 * np.pi + 1e-9:
        return ""
    T = poses_from_values(values, fmt=args.pose_format, euler=args.euler, units=(length, "rad"))
    try:
        check_motion(list(T), min_rotation_deg=min_rotation_deg)
    except HandEyeError:
        return ""
    R = T[:, :3, :3]
    cos = (np.einsum("nij,mij->nm", R, R) - 1) / 2         # trace(R_n^T R_m) = 1 + 2 cos(angle)
    most_deg = float(np.rad2deg(np.arccos(np.clip(cos, -1, 1))).max())
    return (f"; the angle columns look like radians (all within +-2 pi; read as radians the link rotates by up to "
            f"{most_deg:.0f} deg between captures): give --units {length},rad")


def _clock_shift_mm(robot, read: _HandEyeRows, names: list[str], *, link: str, mode: str, T: np.ndarray,
                    T_nuisance: np.ndarray, centre: np.ndarray) -> float:
    """How far a clock offset of CLOCK_PROBE_S moves what it displaces at the image times, at most (mm):
    the camera's centre (eye-in-hand, ``T`` = T_link_cam) or the board's centre (eye-to-hand,
    ``T_nuisance`` = T_link_board, ``centre`` in the board's frame), through FK of the joint log."""
    from rigtools.logs import joints_at

    log = read.log
    t0 = np.clip([read.t_robot_s[n] for n in names], log.t_s[0], max(log.t_s[-1] - CLOCK_PROBE_S, log.t_s[0]))
    t1 = np.minimum(t0 + CLOCK_PROBE_S, log.t_s[-1])
    p_link = np.append(T[:3, 3] if mode == "eye-in-hand" else T_nuisance[:3, :3] @ centre + T_nuisance[:3, 3], 1.0)
    moved = (robot.fk(joints_at(log, t1), link) - robot.fk(joints_at(log, t0), link)) @ p_link
    return 1e3 * float(np.linalg.norm(moved[:, :3], axis=1).max())


def cmd_handeye(args: argparse.Namespace) -> int:
    import datetime as dt
    import sys
    from dataclasses import replace

    from rigtools.logs import frame_index_hint

    from .detect import NotFound, detect
    from .handeye import (KINEMATIC, TIED_MEAN, BoardScaleError, Capture, HandEyeConfig, HandEyeError,
                          InconsistentSessionError, SmallRotationError, calibrate_handeye, clock_caveat,
                          resolve_symmetric_views)
    from .pipeline import TargetChecks, read_gray
    from .report import write_handeye_report
    from .rig_calib import MOVING_RAD_S, joint_speeds_rad_s
    from .targets import load_target, target_to_dict

    # --link and --time-offset default to None so that the guesses made without them are known: both
    # fit a wrong answer as well as the right one (the data cannot tell), so they are recorded and said
    link_given, time_offset_given = args.link is not None, args.time_offset is not None
    args.link = DEFAULT_LINK if args.link is None else args.link
    args.time_offset = 0.0 if args.time_offset is None else args.time_offset
    if not np.isfinite(args.time_offset):
        raise InputError(f"--time-offset must be a number of seconds, got {args.time_offset}")
    folds = _whole_procedure_folds(args, HandEyeConfig)
    rig = load_rig(args.rig)
    report_dir = _report_dir(args, "handeye")
    out = check_output(args.out, args.rig, args.captures or args.poses, args.target)
    rc = rig.camera(args.camera)
    target = load_target(args.target)
    images = Path(args.images)
    if not images.is_dir():
        raise InputError("image folder not found", source=images)
    read = _handeye_rows(args, rig, images)
    rows, skipped, source, timed = read.rows, read.skipped, read.source, read.timed
    captures, joints = [], {}
    checks = TargetChecks(target)
    robot = rig.robot() if any(r[3] is not None for r in rows) else None   # poses from joints: FK's Jacobian too
    if getattr(args, "link_origins", "auto") == "always" and robot is None:
        raise InputError("--link-origins frees the arm's joint origins, which needs joint angles (--captures with "
                         "q1..q7); these poses come without them", source=source)
    for name, _, T_world_link, q in (rows if args.quiet else __import__("tqdm").tqdm(rows, desc="detecting",
                                                                                  unit="image", leave=False)):
        img = read_gray(images / name)
        if (img.shape[1], img.shape[0]) != (rc.camera.width, rc.camera.height):
            raise InputError(f"image is {img.shape[1]}x{img.shape[0]} but camera '{args.camera}' is "
                             f"{rc.camera.width}x{rc.camera.height}", source=images / name)
        det = detect(target, img)
        checks.add(name, img, det)
        if isinstance(det, NotFound):
            skipped[name] = f"no target: {det.reason}"
            continue
        captures.append(Capture(name, T_world_link, target.object_points()[det.ids], det.uv,
                                J_link_q=None if q is None else robot.body_jacobian(q, args.link),
                                J_link_origins=None if q is None else robot.origin_jacobian(q, args.link)))
        if q is not None:
            joints[name] = q
    checks.run(images=images, target_file=args.target)
    if not captures:
        if rows:
            # every paired image was read and none shows the target: the target file is the likely culprit
            reasons = sorted({v[len("no target: "):] for v in skipped.values() if v.startswith("no target: ")})
            raise InputError(f"the target is found in none of the {len(rows)} images paired with a pose (e.g. "
                             f"{reasons[0] if reasons else 'not found'}): check its type, corner counts and "
                             "dictionary against the printed board", source=args.target)
        raise InputError(f"no capture has both an image and a detected target ({len(skipped)} skipped: "
                         + "; ".join(f"{k}: {v}" for k, v in list(skipped.items())[:2])
                         + ("; ..." if len(skipped) > 2 else "") + ")", source=source)
    speeds = None if read.log is None else joint_speeds_rad_s(read.log, [read.t_robot_s[c.name] for c in captures])
    # moving as calib rig's auto mode decides it (the median image's speed): then a clock offset moves every pose.
    # Warned whenever no offset was given, not checked against an estimate as calib rig checks a given one
    # (rig_calib.check_given_offset): that search re-solves calib rig's session graph (a Session and its views,
    # which this command does not build) some 20-30 times, several times this command's own cost; the warning
    # costs nothing, and --time-offset 0 silences it where the clocks are known to agree
    moving = speeds is not None and float(np.median(speeds)) > MOVING_RAD_S
    unchecked_clock_rad_s = float(speeds.max()) if moving and not time_offset_given else None
    intr = rc.calibration.get("intrinsics", {}) if isinstance(rc.calibration, dict) else {}
    cfg = HandEyeConfig(refine_intrinsics=args.refine_intrinsics, estimator=args.estimator,
                        whole_procedure_folds=folds, rejected_lens=getattr(args, "rejected_lens", "refit-radial"),
                        link_origins={"always": True, "never": False}.get(getattr(args, "link_origins", "auto"), "auto"))
    flipped: list[str] = []
    try:
        if getattr(target, "symmetric", False):
            captures, flipped = resolve_symmetric_views(rc.camera, captures,
                                                        centre=target.object_points().mean(axis=0))
        if not args.quiet:
            print(f"solving {args.mode} from {len(captures)} captures (7 closed forms, then gtsam with the noise "
                  "model estimated from the session, then leave-one-capture-out) ...", file=sys.stderr, flush=True)
        res = calibrate_handeye(rc.camera, captures, mode=args.mode, config=cfg,
                                intrinsics_rms_px=intr.get("rms_px"), poses_from_log=bool(args.poses),
                                intrinsics_covariance=_intrinsics_covariance(rc.calibration),
                                unchecked_clock_rad_s=unchecked_clock_rad_s)
    except BoardScaleError as exc:
        raise InputError(str(exc), source=args.target) from None
    except SmallRotationError as exc:
        hint = _radians_hint(args, read.poses, [c.name for c in captures], min_rotation_deg=cfg.min_rotation_deg)
        raise InputError(f"{exc}{hint}", source=source) from None
    except InconsistentSessionError as exc:
        raise InputError(f"{exc}{clock_caveat(unchecked_clock_rad_s)}{frame_index_hint(read.timed_images)}",
                         source=source) from None
    except HandEyeError as exc:
        raise InputError(str(exc), source=source) from None
    notes = []      # the command's own warnings: what the inputs leave to a guess the data cannot check
    if args.poses and not link_given and args.mode == "eye-in-hand":
        # eye-in-hand writes T_<link>_cam: poses of another link (libfranka's O_T_EE is panda_hand_tcp, 10 cm
        # and 45 deg from the flange) give a transform off by that offset at the same rms. Eye-to-hand is not
        # warned: poses of another link only change the board's pose on it (T_link_board absorbs the constant
        # offset), T_world_cam is the same
        notes.append(f"--poses read as T_world_{DEFAULT_LINK} (the flange; the default --link): libfranka's O_T_EE "
                     "is panda_hand_tcp's pose, give --link panda_hand_tcp for it (or --link LINK for the link the "
                     "log records)")
    shift_mm = None
    if moving:
        shift_mm = _clock_shift_mm(rig.robot(), read, res.captures_used, link=args.link, mode=args.mode, T=res.T,
                                   T_nuisance=res.T_nuisance, centre=target.object_points().mean(axis=0))
    if unchecked_clock_rad_s is not None:
        what = "camera" if args.mode == "eye-in-hand" else "board"
        notes.append(f"the robot moves up to {unchecked_clock_rad_s:.2f} rad/s at the image times and --time-offset "
                     f"was not given (0 used): a clock offset of {1e3 * CLOCK_PROBE_S:.0f} ms moves the {what} by "
                     f"about {shift_mm:.1f} mm; estimate it with anyview calib rig --time-offset estimate, or give "
                     "--time-offset S")
    calibration = dict(rc.calibration)
    std = res.std_deg_mm
    calibration["handeye"] = {
        "method": (f"{res.estimator}, chosen by leave-one-capture-out error" if res.estimator.startswith("closed-form")
                   else "the mean of the candidates tied with the best (" + ", ".join(res.selection["tied_mean"]["members"])
                   + "), chosen by leave-one-capture-out error" if res.estimator == TIED_MEAN
                   else f"{res.method} closed form, then T, the board pose and the joints' constant offsets refined "
                   f"(Levenberg-Marquardt, {KINEMATIC})" if res.estimator == KINEMATIC
                   else f"{res.method} closed form, then gtsam joint refinement ({res.estimator})"),
        "mode": args.mode, "link": args.link, "link_given": link_given,
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        ("captures" if args.captures else "poses"): str(Path(source).resolve()),
        **({} if args.captures else {"pose_format": args.pose_format}),
        **({"time_offset_s": args.time_offset, "time_offset_given": time_offset_given} if timed else {}),
        **({} if speeds is None else {"max_joint_speed_rad_s": float(speeds.max()), "robot_moves_at_images": moving}),
        **({} if shift_mm is None else {"camera_shift_per_10ms_mm" if args.mode == "eye-in-hand"
                                        else "board_shift_per_10ms_mm": shift_mm}),
        "target": target_to_dict(target),
        "rms_px": res.rms_px, "per_capture_rms_px": res.per_capture_rms_px, "std": std,
        **res.summary(),
        "closed_forms": res.closed_forms, "captures_used": res.captures_used,
        "captures_rejected": res.captures_rejected, "captures_skipped": skipped,
        **({"symmetric_views_flipped": flipped} if getattr(target, "symmetric", False) else {}),
        "refined_intrinsics": res.intrinsics_std is not None, "warnings": [*notes, *res.warnings],
        "T_nuisance": {"name": "T_world_board" if args.mode == "eye-in-hand" else "T_link_board",
                       "matrix": res.T_nuisance.tolist()},
    }
    if res.joint_offsets is not None:
        calibration["handeye"]["joint_offsets"] = {**res.joint_offsets, "joints": rig.robot().joint_names(args.link)}
    refit = (res.intrinsics_bias or {}).get("refit")
    if refit:
        # the lens's k1, k2 were refitted from these captures: the rig's covariance carries theirs, and says so
        calibration["covariance"] = _merge_covariance(calibration.get("covariance"), ["dist0", "dist1"],
                                                      np.asarray(res.intrinsics_bias["radial"]["cov"]))
        calibration["handeye"]["distortion_refitted"] = refit
    calibration["covariance"] = _merge_covariance(calibration.get("covariance"),
                                                  ["rx", "ry", "rz", "tx", "ty", "tz"], res.covariance)
    if args.mode == "eye-in-hand":
        cam = RigCamera(args.camera, res.camera, mount=args.link, T_link_cam=res.T, calibration=calibration)
    else:
        cam = RigCamera(args.camera, res.camera, T_world_cam=res.T, calibration=calibration)
    new_rig = rig.with_camera(cam)
    if res.joint_offsets is not None and res.joint_offsets["used"]:
        # the transform is for the arm with these offsets: the rig's FK adds them from now on (to those the
        # input rig already had: its FK made these captures' poses)
        old = dict(rig.joint_offsets_rad or {})
        new = {n: old.get(n, 0.0) + float(np.deg2rad(v))
               for n, v in zip(calibration["handeye"]["joint_offsets"]["joints"], res.joint_offsets["deg"])}
        new_rig = replace(new_rig, joint_offsets_rad={**old, **new})
        if "origin_offsets_mm" in res.joint_offsets:
            # the joint origins' errors, x y z per joint of the log, added to those the input rig had
            o_old = dict(rig.origin_offsets_m or {})
            o = np.asarray(res.joint_offsets["origin_offsets_mm"]).reshape(-1, 3) / 1e3
            o_new = {n: tuple(np.add(o_old.get(n, (0.0, 0.0, 0.0)), v).tolist())
                     for n, v in zip(calibration["handeye"]["joint_offsets"]["joints"], o)}
            new_rig = replace(new_rig, origin_offsets_m={**o_old, **o_new})
    if args.poses and rig.urdf is None and (rig.links is not None or args.link not in rig.robot().links):
        # a robot known only by its logged poses (no URDF): the rig records the link names
        new_rig = replace(new_rig, links=tuple(dict.fromkeys([*(rig.links or ()), args.link])))
    report_dir.mkdir(parents=True, exist_ok=True)
    from .show import handeye_result_scene
    robot = new_rig.robot() if joints else None     # with the joint offsets the result's T is for, if any
    scene = handeye_result_scene(res, captures, camera_name=args.camera, extent=target.extent(), robot=robot,
                                 joints=joints or None, link=args.link)
    page = write_handeye_report(res, report_dir, camera_name=args.camera, skipped=skipped, scene=scene)
    save_rig(new_rig, out)
    key = "T_link_cam" if args.mode == "eye-in-hand" else "T_world_cam"
    t = res.T[:3, 3]
    print(f"camera '{args.camera}' {args.mode}: {key} translation [{t[0]:.5f}, {t[1]:.5f}, {t[2]:.5f}] m "
          f"(std {std['tx_mm']:.2f}, {std['ty_mm']:.2f}, {std['tz_mm']:.2f} mm; rotation std "
          f"{max(std['rx_deg'], std['ry_deg'], std['rz_deg']):.3f} deg)")
    print(f"best closed form {res.method}; after gtsam rms {res.rms_px:.3f} px over {len(res.captures_used)} captures")
    if res.selection is not None:
        print(f"estimator {res.estimator} (leave-one-capture-out rms " + ", ".join(
            f"{k} {v:.3f} px" for k, v in res.selection["leave_one_out_rms_px"].items())
            + f"; tied with the best: {', '.join(res.selection['ties'])}; "
            + ("their mean is within the tie and is reported)" if res.estimator == TIED_MEAN
               else "the smallest spread wins)"))
    if res.whole_procedure is not None:
        w = res.whole_procedure
        print(f"whole procedure refitted on {w['folds']} leave-out subsets: std " + ", ".join(
            f"{k.split('_')[0]} {v:.3g}" for k, v in w["std"].items()) + f" (deg, mm); reported std: {res.std_source}")
    if res.joint_offsets is not None:
        jo = calibration["handeye"]["joint_offsets"]
        print(("joint offsets estimated and used (kept in the rig: robot.joint_offsets_rad)" if jo["used"]
               else "joint offsets estimated, not chosen")
              + f" ({jo['determined']} of {len(jo['deg'])} determined by the session; deg, +- std): " + ", ".join(
                  f"{n} {v:+.3f} +- {s:.3f}" for n, v, s in zip(jo["joints"], jo["deg"], jo["std_deg"])))
        if "origin_offsets_mm" in jo:
            o = np.asarray(jo["origin_offsets_mm"]).reshape(-1, 3)
            print(f"joint origins' errors estimated (prior std {jo['origin_prior_std_mm']:.3f} mm from the session"
                  + ("; kept in the rig: robot.origin_offsets_m" if jo["used"] else "") + "; mm): " + ", ".join(
                      f"{n} [{v[0]:+.2f} {v[1]:+.2f} {v[2]:+.2f}]" for n, v in zip(jo["joints"], o)))
    if res.loo is not None:
        print(f"leave-one-capture-out prediction: rms {res.loo['rms_px']:.3f} px, {res.loo['rms_mm']:.2f} mm at the "
              f"board (worst {res.loo['worst']}: {res.loo['per_capture'][res.loo['worst']]['px']:.2f} px)")
    if flipped:
        print(f"symmetric board: the robot's motion fixed the corner order; reversed in {', '.join(flipped)}")
    for name, reason in sorted({**skipped, **res.captures_rejected}.items()):
        print(f"skipped: {name}: {reason}")
    for w in [*notes, *res.warnings]:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out} and the report {page}")
    return 0


def _register_handeye(cli) -> None:
    p = cli.command("handeye", group="calib", group_help=GROUP_HELP, handler=cmd_handeye,
                    help="Hand-eye calibration of a wrist camera (eye-in-hand) or a fixed camera (eye-to-hand) "
                         "through the robot's FK: every OpenCV closed form, then a gtsam joint refinement.",
                    example="anyview calib handeye --rig rig.yaml --camera wrist --mode eye-in-hand --target "
                            "aprilgrid.yaml --captures captures.csv --images shots/ --out rig_he.yaml  (or --poses "
                            "poses.csv --link panda_hand_tcp)")
    p.add_argument("--rig", required=True, help="rig file with the camera's intrinsics")
    p.add_argument("--camera", required=True, help="camera name in the rig")
    p.add_argument("--mode", required=True, choices=("eye-in-hand", "eye-to-hand"),
                   help="eye-in-hand: camera on --link, board fixed; eye-to-hand: camera fixed, board on --link")
    p.add_argument("--target", required=True, help="target file")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--captures", help="CSV: column image plus one column per joint (radians), through FK; or a "
                     "joint log (column t in seconds, no column image) with the images named by their timestamps "
                     "(12.345678.png), the joints interpolated at each image's time (see --time-offset)")
    src.add_argument("--poses", help="pose log: T_world_<link> of --link per image, laid out as --pose-format says")
    from rigtools.logs import POSE_FORMATS
    p.add_argument("--pose-format", choices=tuple(POSE_FORMATS), default="xyzq",
                   help="layout of --poses: " + "; ".join(f"{k}: {v}" for k, v in POSE_FORMATS.items()))
    p.add_argument("--euler", default="xyz", help="axis order of the angles for --pose-format xyzeuler (default xyz)")
    p.add_argument("--units", default=None, help="LENGTH,ANGLE of --poses, e.g. mm,deg (default m, and rad for "
                   "xyzrotvec; xyzeuler needs it: its angles may be either)")
    p.add_argument("--max-time-diff-s", type=float, default=0.05,
                   help="--pose-format tum: largest time between an image and its nearest pose (default 0.05)")
    p.add_argument("--time-offset", type=float, default=None, metavar="S",
                   help="images matched by time (a joint log as --captures, or --pose-format tum): camera clock minus "
                        "robot clock, seconds (default 0); the image named t gets the joints or pose logged at t - S "
                        "(e.g. 0.04: image 10.040.png, joints at 10.000). Not given while the joint log shows the "
                        "robot moving at the image times: a warning (calibration.handeye.time_offset_given false)")
    p.add_argument("--images", required=True, help="folder of the capture images")
    p.add_argument("--link", default=None, help=f"the link the camera (or board) rides on (default {DEFAULT_LINK}; "
                   "with --poses: the link whose pose is logged, e.g. panda_hand_tcp for libfranka's O_T_EE; --poses "
                   "eye-in-hand without it: a warning, calibration.handeye.link_given false)")
    p.add_argument("--out", required=True, help="output rig file")
    p.add_argument("--refine-intrinsics", action="store_true", help="also refine fx, fy, cx, cy")
    p.add_argument("--rejected-lens", choices=("refit-radial", "inflate"), default="refit-radial",
                   help="when the images reject the camera's given distortion: refit-radial (default) redoes the "
                        "calibration with k1, k2 where the corners put them (the rig written carries them, the std "
                        "their uncertainty); inflate keeps the given lens and adds the bias it causes to the std")
    p.add_argument("--link-origins", nargs="?", const="always", default="auto", choices=("auto", "always", "never"),
                   help="with joints (--captures): whether the joint-offset candidate frees the joint origins' "
                        "translation errors too, under a prior the session estimates (the rig written keeps them "
                        "when chosen: robot.origin_offsets_m); auto (default): where the corners show link errors "
                        "(a likelihood-ratio test, 95 %%); the bare flag: always")
    p.add_argument("--estimator", choices=("auto", "errors-in-variables", "reprojection"), default="auto",
                   help="auto (default): the lowest leave-one-capture-out error among both estimators and every "
                        "OpenCV closed form, a tie (within one standard error) going to the one that moves least when "
                        "captures are left out (Andreff and Li only as the lowest: they drift on real data); "
                        "errors-in-variables: link poses free under the "
                        "robot-pose noise learned from the session; reprojection: corner reprojection at the logged "
                        "poses, its std from the captures' own residuals (cluster-robust sandwich)")
    _add_whole_procedure_option(p, "captures", "40; a near tie's folds, which redo the choice, at most 10")
    p.add_argument("--report", help="report folder (default: beside --out)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


# ---- anyview calib plan (issue 23 item 4) ---------------------------------------------------------

def _plan_views(args, rig, robot, target) -> tuple[list, list[str], object]:
    """The cameras to plan for as ``calib.plan.PlanView``s, notes on what was assumed, and the rig
    to draw (with a nominal wrist pose for a mounted camera not yet calibrated)."""
    from rigtools.se3 import make_transform, matrix_from_rpy

    from .plan import PlanView
    from .synthetic import default_handeye_geometry

    fixed_board = args.board == "fixed"
    if not fixed_board and args.board not in robot.links:
        raise InputError(f"--board: link '{args.board}' is not in the robot {robot.path.name} (give 'fixed' or one "
                         f"of {', '.join(robot.links)})", source=args.rig)
    T_default_cam, T_default_board = default_handeye_geometry(target, "eye-in-hand" if fixed_board else "eye-to-hand")
    if args.board_pose is not None:
        x, y, z, roll, pitch, yaw = args.board_pose
        T_board = make_transform(matrix_from_rpy(np.deg2rad([roll, pitch, yaw])), [x, y, z])
    else:
        T_board = T_default_board
    names = args.camera or [n for n, rc in rig.cameras.items()
                            if (rc.is_mounted or not rc.has_pose) == fixed_board]
    if not names:
        raise InputError("no camera to plan for: --board fixed needs a wrist camera (mount in the rig), a board on a "
                         "link needs a fixed camera (T_world_cam)", source=args.rig)
    views, notes, draw_rig = [], [], rig
    for name in names:
        rc = rig.camera(name)
        if fixed_board and rc.has_pose and not rc.is_mounted:
            raise InputError("is a fixed camera: with --board fixed it sees the same view at every capture; plan for "
                             "the wrist camera, or put the board on a link (--board LINK)", source=args.rig,
                             camera=name)
        if not fixed_board and rc.is_mounted:
            raise InputError(f"rides on {rc.mount}: with the board on {args.board} plan for fixed cameras, or use "
                             "--board fixed", source=args.rig, camera=name)
        if not fixed_board and not rc.has_pose:
            raise InputError("has no T_world_cam: a board carried by the robot can only be planned for a fixed camera "
                             "whose rough pose is known", source=args.rig, camera=name)
        if fixed_board:
            if rc.is_mounted:
                if rc.mount not in robot.links:
                    raise InputError(f"mount '{rc.mount}' is not in the robot", source=args.rig, camera=name)
                link, T = rc.mount, rc.T_link_cam
            else:
                link, T = "panda_link8", T_default_cam
                notes.append(f"camera {name}: no pose yet, planned for a nominal wrist mount on panda_link8 "
                             f"(6 cm off the flange axis, looking along it)")
                draw_rig = draw_rig.with_camera(RigCamera(name, rc.camera, mount=link, T_link_cam=T,
                                                          calibration=rc.calibration))
            views.append(PlanView(name, rc.camera, "wrist", link, T, T_board))
        else:
            views.append(PlanView(name, rc.camera, "fixed", args.board, rc.T_world_cam, T_board))
    return views, notes, draw_rig


def cmd_plan(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from rigtools.draw import board_outline, draw_scene
    from rigtools.io import atomic_path, write_text_atomic

    from .plan import PlanConfig, format_plan_csv, path_length, plan_captures, rotation_spread
    from .show import PANDA_READY_Q, rig_scene
    from .targets import load_target

    rig = load_rig(args.rig)
    target = load_target(args.target)
    out = check_output(args.out, args.rig, args.target)
    preview = out.with_suffix(".png")
    if preview.resolve() in {Path(args.rig).resolve(), Path(args.target).resolve()}:
        raise InputError("the preview picture would overwrite an input; choose another --out", source=preview)
    if not 3 <= args.n <= 500:
        raise InputError(f"--n must be between 3 and 500 (hand-eye needs at least 3 captures), got {args.n}")
    if args.samples < args.n:
        raise InputError(f"--samples ({args.samples}) must be at least --n ({args.n})")
    robot = rig.robot()
    views, notes, draw_rig = _plan_views(args, rig, robot, target)
    cfg = PlanConfig(n=args.n, margin_px=args.margin_px, max_view_deg=args.max_view_deg, samples=args.samples,
                     seed=args.seed)
    plan = plan_captures(robot, views, target, config=cfg, start_q=np.array(PANDA_READY_Q), progress=not args.quiet)
    scene = rig_scene(draw_rig, q=plan.q, end_link="panda_hand" if "panda_hand" in robot.links else None,
                      title=f"capture plan {out.name}",
                      notes=(f"{len(plan.q)} planned captures ({', '.join(v.name for v in views)}), in order", *notes))
    v = views[0]
    boards = (board_outline(target.extent(), v.T_board)[None] if v.kind == "wrist"
              else board_outline(target.extent(), robot.fk(plan.q, v.link) @ v.T_board))
    scene = replace(scene, boards=boards if scene.boards is None else np.concatenate([scene.boards, boards]))
    write_text_atomic(out, format_plan_csv(plan.q))
    with atomic_path(preview) as tmp:
        draw_scene(scene, tmp)
    s = rotation_spread(plan.T_world_link)
    print(f"planned {len(plan.q)} captures from {plan.n_feasible} feasible of {plan.n_sampled} sampled configurations "
          f"(rejected: " + ", ".join(f"{k} {n}" for k, n in plan.rejected.items()) + ")")
    print(f"rotation spread of {plan.moving_link}: smallest pairwise {s['min_pair_deg']:.1f} deg, mean "
          f"{s['mean_pair_deg']:.1f} deg, axis spread {s['axis_spread']:.2f}; joint path "
          f"{path_length(plan.q, np.arange(len(plan.q)), np.array(PANDA_READY_Q)):.2f} rad from the ready pose")
    for n in notes:
        print(f"note: {n}")
    print(f"wrote {out} and the preview {preview}")
    return 0


def _register_plan(cli) -> None:
    from .plan import PlanConfig

    d = PlanConfig()
    p = cli.command("plan", group="calib", group_help=GROUP_HELP, handler=cmd_plan,
                    help="Plan hand-eye captures: Panda joint configurations within the limits, free of self- and "
                         "table collision, each showing the whole board to every planned camera at a good angle "
                         "and size, spread in rotation, ordered for a short path (PLAN.csv and PLAN.png).",
                    example="anyview calib plan --rig rig.yaml --target aprilgrid.yaml --board fixed --n 15 "
                            "--out plan.csv  (or --board panda_link8 for fixed cameras)")
    p.add_argument("--rig", required=True, help="rig file: the cameras' intrinsics; a wrist camera's mount + "
                   "T_link_cam (a nominal wrist pose when it has none yet), a fixed camera's T_world_cam")
    p.add_argument("--target", required=True, help="target file")
    p.add_argument("--board", required=True, help="'fixed' (board on the table, wrist cameras) or the LINK that "
                   "carries the board (fixed cameras)")
    p.add_argument("--n", type=int, required=True, help="number of captures")
    p.add_argument("--out", required=True, help="output CSV (order, panda_joint1..7); the preview is beside it (.png)")
    p.add_argument("--camera", action="append", help="camera to plan for (repeat; default: every wrist camera for "
                   "--board fixed, every fixed camera for a board on a link)")
    p.add_argument("--board-pose", type=float, nargs=6, metavar=("X", "Y", "Z", "ROLL_DEG", "PITCH_DEG", "YAW_DEG"),
                   help="board pose: T_world_board for --board fixed, T_link_board on a link (metres, URDF rpy in "
                        "degrees; default: on the table 0.5 m in front of the base / on the flange)")
    p.add_argument("--margin-px", type=float, default=d.margin_px,
                   help=f"every board point this far inside the image (default {d.margin_px:g})")
    p.add_argument("--max-view-deg", type=float, default=d.max_view_deg,
                   help=f"largest board-normal to optical-axis angle (default {d.max_view_deg:g})")
    p.add_argument("--samples", type=int, default=d.samples,
                   help=f"most joint configurations drawn (default {d.samples})")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same plan)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


# ---- anyview calib rig (issue 23 items 1, 2) --------------------------------------------------------

def _time_offset_arg(text: str):
    """--time-offset of calib rig: ``estimate``, or seconds (``0`` included)."""
    if text == "estimate":
        return "estimate"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be 'estimate' or a number of seconds, got {text!r}") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds, got {text!r}")
    return value


def cmd_rig(args: argparse.Namespace) -> int:
    """``--session``, or ``--bag`` turned into a session folder first (in a temporary folder beside ``--out``,
    removed afterwards: the bag is never written to)."""
    import shutil
    import tempfile

    if (args.session is None) == (args.bag is None):
        raise InputError("give either --session SESSION or --bag BAG (with --images, --joints, --rig, --target, "
                         "--board)", key="--session")
    if args.session is not None:
        return _calib_rig(args)
    missing = [f"--{k}" for k in ("images", "joints", "rig", "target", "board") if getattr(args, k) is None]
    if missing:
        raise InputError(f"--bag also needs {', '.join(missing)}", source=args.bag)
    # before anything is created: the output is never the bag, the rig or the target, nor inside the bag
    check_output(args.out, args.bag, args.rig, args.target)
    parent = Path(args.out).resolve().parent
    tmp = Path(tempfile.mkdtemp(prefix=".bag-session.", dir=parent))
    try:
        session, _ = session_from_bag_args(args, tmp / "session", quiet=args.quiet,
                                           intrinsics_optional=args.intrinsics == "calibrate")
        args.session = str(session)
        return _calib_rig(args)
    except InputError as e:
        raise _from_bag_error(e, staged=tmp / "session", args=args) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _from_bag_error(e: InputError, *, staged: Path, args: argparse.Namespace) -> InputError:
    """``e`` naming the bag and the topic a file of the staged session came from, instead of that
    file: the session folder made from the bag is temporary and is gone when the user reads the line."""
    if e.source is None:
        return e
    try:
        rel = Path(e.source).resolve().relative_to(staged.resolve())
    except ValueError:
        return e                    # a file the user gave (the rig, the target, the output)
    cameras = {cam: topic for topic, cam in parse_topic_cameras(args.images).items()}
    head = rel.parts[0] if rel.parts else ""
    if head in cameras:
        what = f"images of topic {cameras[head]}" + (f" ({'/'.join(rel.parts[1:])})" if len(rel.parts) > 1 else "")
    elif head == "joints.csv":
        what = f"joint states of topic {args.joints}"
    else:
        what = f"the session made from it ({rel.as_posix() or 'its folder'})"
    return InputError(f"{what}: {e.detail}", source=args.bag, camera=e.camera, key=e.key)


def _calib_rig(args: argparse.Namespace) -> int:
    import sys

    from .pipeline import calibration_block
    from .rig_calib import RigCalibConfig, calibrate_rig, detect_views
    from .session import load_session, session_inputs

    out = check_output(args.out, *session_inputs(args.session))
    offset = args.time_offset if args.time_offset is not None else "auto"
    session = load_session(args.session, time_offset_s=offset if isinstance(offset, float) else 0.0,
                           intrinsics_optional=args.intrinsics == "calibrate")
    if getattr(session.target, "symmetric", False):
        raise InputError("the target is 180-degree symmetric (a checkerboard with cols + rows even): calib rig needs "
                         "an asymmetric target (odd cols + rows, ChArUco or AprilGrid)",
                         source=session.root / "session.yaml")
    say = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    views, skipped = detect_views(session, progress=not args.quiet)
    sol = calibrate_rig(session, views, config=RigCalibConfig(intrinsics=args.intrinsics, time_offset=offset),
                        progress=say)
    rig = session.rig
    for c in session.cameras:
        rc = rig.cameras[c]
        calibration = dict(rc.calibration)
        block = dict(sol.blocks[c])
        block["images_without_target"] = {k.split("/", 1)[1]: v for k, v in skipped.items() if k.startswith(c + "/")}
        calibration["handeye"] = block
        if c in sol.intrinsics:
            # recorded as calib intrinsics records it: the calibration the graph started from
            res = sol.intrinsics[c]
            intr = calibration_block(res, target=session.target, images=session.root / c,
                                     images_not_found=block["images_without_target"])
            intr["method"] += (" on the session's images (anyview calib rig --intrinsics calibrate); the rig's K is "
                               "that start with fx, fy, cx, cy refined in the rig graph (calibration.handeye."
                               "intrinsics_std)")
            calibration["intrinsics"] = intr
            calibration["covariance"] = _merge_covariance(calibration.get("covariance"), res.param_names,
                                                          res.covariance, replaces_dist=True)
        calibration["covariance"] = _merge_covariance(calibration.get("covariance"),
                                                      ["rx", "ry", "rz", "tx", "ty", "tz"], sol.covariance[c])
        new = RigCamera(c, sol.cameras[c], mount=rc.mount, calibration=calibration,
                        **({"T_link_cam": sol.T_parent_cam[c]} if rc.mount is not None
                           else {"T_world_cam": sol.T_parent_cam[c]}))
        rig = rig.with_camera(new)
    save_rig(rig, out, calibration={"session": sol.session})
    why = "given" if sol.time_offset_source == "given" else "robot still at the images"
    off = (f"{sol.time_offset_s * 1e3:+.2f} +- {sol.time_offset_std_s * 1e3:.2f} ms (estimated)"
           if sol.time_offset_source == "estimate" else f"{sol.time_offset_s * 1e3:+.2f} ms ({why})")
    print(f"clock offset (camera minus robot): {off}")
    for c in session.cameras:
        if c in sol.intrinsics:
            lines = _intrinsics_lines(c, sol.intrinsics[c])
            print(f"{lines[0]} (calibrated from the session's images; {lines[2]}), then refined in the graph")
            for w in sol.intrinsics[c].warnings:
                print(f"warning: camera '{c}' intrinsics: {w}", file=sys.stderr)
        elif args.intrinsics == "calibrate":
            print(f"camera '{c}': {sol.blocks[c]['intrinsics_source']}")
    check = sol.session.get("time_offset_check")
    if check is not None and check["consistent"] is False:
        # kept as given (the user decides), but never silently: a wrong offset on a moving arm fits a wrong rig
        print(f"warning: --time-offset {check['given_s'] * 1e3:+.2f} ms given; the session's motion puts the clock "
              f"offset at {check['estimated_s'] * 1e3:+.1f} +- {check['std_s'] * 1e3:.1f} ms (camera minus robot; "
              "--time-offset estimate uses it)", file=sys.stderr)
    for c in session.cameras:
        b, st = sol.blocks[c], sol.blocks[c]["std"]
        key = "T_link_cam" if rig.cameras[c].mount is not None else "T_world_cam"
        t = sol.T_parent_cam[c][:3, 3]
        loo = b.get("leave_one_out", {})
        held = f", leave-one-out {loo['rms_px']:.3f} px" if "rms_px" in loo else ""
        print(f"camera '{c}' through {b['through']}: {key} translation [{t[0]:.5f}, {t[1]:.5f}, {t[2]:.5f}] m (std "
              f"{st['tx_mm']:.2f}, {st['ty_mm']:.2f}, {st['tz_mm']:.2f} mm; rotation std "
              f"{max(st['rx_deg'], st['ry_deg'], st['rz_deg']):.3f} deg), rms {b['rms_px']:.3f} px over "
              f"{b['views']['images']} images{held}")
    for k, v in sol.session["cross_camera"].items():
        print(f"cross-camera {k}: {v['rms_px']:.3f} px")
    for name, reason in sorted(skipped.items()):
        print(f"no target: {name}: {reason}")
    print(f"wrote {out}")
    return 0


def _register_rig(cli) -> None:
    p = cli.command("rig", group="calib", group_help=GROUP_HELP, handler=cmd_rig,
                    help="Every camera of a rig from one capture session (CONTRACT.md 'Calibration session'): wrist "
                         "cameras through FK, fixed cameras through the shared board, one gtsam graph; the "
                         "camera-minus-robot clock offset estimated when the robot moves during the captures.",
                    example="anyview calib rig --session session/ --out rig_calibrated.yaml --time-offset estimate\n  "
                            "anyview calib rig --bag capture.bag --images /wrist/image_raw=wrist /left/image_raw=left "
                            "--joints /joint_states --rig rig.yaml --target aprilgrid.yaml --board fixed --out rig_cal.yaml")
    p.add_argument("--session", help="session folder (session.yaml, joints.csv, one folder per camera); or --bag")
    p.add_argument("--out", required=True, help="output rig file (every camera's pose, calibration.session)")
    add_bag_arguments(p, required=False)
    p.add_argument("--intrinsics", choices=("keep", "refine", "calibrate"), default="keep",
                   help="keep the rig's intrinsics (default); refine fx, fy, cx, cy in the graph; or calibrate "
                        "each camera's intrinsics from its own images of the session first (as calib intrinsics "
                        "does, the rig's model or opencv; recorded in calibration.intrinsics), then refine them: a "
                        "wrist camera, or a fixed camera with the board on a link; a fixed camera looking at a fixed "
                        "board sees one view and keeps the rig's intrinsics (refused without). The rig may omit K "
                        "and dist (and the size) of a camera only with calibrate")
    p.add_argument("--time-offset", type=_time_offset_arg, default=None, metavar="estimate|S",
                   help="camera clock minus robot clock: 'estimate', or seconds (e.g. 0, 0.04); default: estimate "
                        "when the robot moves at the image times, else 0. Seconds given while the robot moves are "
                        "kept, but checked against the estimate (calibration.session.time_offset_check; a warning "
                        "when they differ by more than 3 std of it)")
    p.add_argument("--quiet", action="store_true", help="no progress messages")


def parse_topic_cameras(pairs: list[str], *, flag: str = "--images") -> dict[str, str]:
    """``["TOPIC=CAMERA", ...]`` as an ordered mapping topic -> camera (a topic once)."""
    out: dict[str, str] = {}
    for pair in pairs:
        topic, sep, camera = pair.rpartition("=")
        if not sep or not topic or not camera:
            raise InputError(f"{flag} '{pair}': expected TOPIC=CAMERA, e.g. /wrist/image_raw=wrist")
        if topic in out:
            raise InputError(f"{flag}: topic '{topic}' given twice")
        out[topic] = camera
    return out


def add_bag_arguments(p, *, required: bool = True) -> None:
    """The bag flags (``--bag``, ``--images TOPIC=CAMERA ...``, ``--joints``, ``--stamp``, and the session's
    ``--rig``, ``--target``, ``--board``), shared by
    ``calib session-from-bag`` and any command that reads a capture from a bag (``calib rig --bag``)."""
    p.add_argument("--bag", required=required, help="ROS 1 FILE.bag, ROS 2 bag DIR (metadata.yaml + .db3/.mcap), "
                   "or FILE.mcap")
    p.add_argument("--images", required=required, nargs="+", metavar="TOPIC=CAMERA",
                   help="image topics (sensor_msgs/Image or CompressedImage) and the rig camera each one shows")
    p.add_argument("--joints", required=required, metavar="TOPIC", help="sensor_msgs/JointState topic (joints by "
                   "name in any order; joints not in the rig's robot, e.g. the gripper's, are dropped)")
    p.add_argument("--stamp", choices=("header", "receive"), default="header",
                   help="image and joint times: header (default: each message's header.stamp, when it was "
                        "captured) or receive (the bag's record time, when the recorder got it)")
    # what the session.yaml written from the bag names (calib rig --bag: only with --bag)
    p.add_argument("--rig", required=required, help="rig file (cameras with intrinsics, or without for calib rig "
                   "--intrinsics calibrate; poses not needed)")
    p.add_argument("--target", required=required, help="target file")
    p.add_argument("--board", required=required, help="'fixed' (board stays put) or the LINK the board rides on")


def session_from_bag_args(args: argparse.Namespace, out: str | Path, *, quiet: bool = False,
                          intrinsics_optional: bool = True):
    """``bag_to_session`` from the flags of ``add_bag_arguments`` plus ``--rig``, ``--target``, ``--board``;
    prints what was read unless ``quiet``. ``intrinsics_optional``: the rig's cameras may come without ``K``
    (a session for ``calib rig --intrinsics calibrate``). Returns (session folder, capture)."""
    from .bag import bag_to_session, ns_text

    images = parse_topic_cameras(args.images)
    out, capture = bag_to_session(bag=args.bag, images=images, joints_topic=args.joints, rig=args.rig,
                                  target=args.target, board=args.board, out=out, stamp=args.stamp,
                                  intrinsics_optional=intrinsics_optional, progress=not quiet)
    if not quiet:
        j = capture.joints
        for topic, cam in images.items():
            ims = capture.images[cam]
            print(f"camera '{cam}' ({topic}): {len(ims)} images, {ns_text(ims[0][0])} to {ns_text(ims[-1][0])} s")
        print(f"joints ({args.joints}): {len(j.t_ns)} rows of {', '.join(j.joint_names) or 'no joint'}, "
              f"{ns_text(int(j.t_ns[0]))} to {ns_text(int(j.t_ns[-1]))} s"
              + "".join(f"; {k}: {v} messages skipped" for k, v in j.skipped.items()))
        print(f"times: {'message header stamps' if args.stamp == 'header' else 'the bag record (receive) times'}")
    return out, capture


def cmd_session_from_bag(args: argparse.Namespace) -> int:
    out, _ = session_from_bag_args(args, args.out, quiet=args.quiet)
    print(f"wrote the session {out}")
    return 0


def _register_session_from_bag(cli) -> None:
    p = cli.command("session-from-bag", group="calib", group_help=GROUP_HELP, handler=cmd_session_from_bag,
                    help="Turn a ROS bag (ROS 1 .bag, a ROS 2 bag folder, or one .mcap file) into a calibration "
                         "session folder: every image message (sensor_msgs/Image raw or CompressedImage JPEG/PNG) "
                         "as SESSION/<camera>/<t>.png, the rig's joints from sensor_msgs/JointState as "
                         "joints.csv, and session.yaml; t is the message header stamp (exact nanoseconds).",
                    example="anyview calib session-from-bag --bag capture.bag --images /wrist/image_raw=wrist "
                            "/cam_left/image_raw/compressed=left --joints /joint_states --rig rig.yaml "
                            "--target aprilgrid.yaml --board fixed --out session/")
    add_bag_arguments(p)
    p.add_argument("--out", required=True, help="session folder to create (new or empty)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary (only the last line)")
