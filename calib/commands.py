"""``anyview calib ...`` commands and ``anyview rig export``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rigtools.errors import InputError
from rigtools.io import check_output
from rigtools.rig import Rig, RigCamera, load_rig, save_rig

GROUP_HELP = "Calibration: camera intrinsics and hand-eye."


def _merge_covariance(old: dict | None, names: list[str], matrix: np.ndarray) -> dict:
    """Replace the intrinsic block of a camera covariance, keeping any pose block (independent)."""
    keep = [] if not old else [n for n in old.get("names", []) if n in ("rx", "ry", "rz", "tx", "ty", "tz")]
    all_names = keep + list(names)
    M = np.zeros((len(all_names), len(all_names)))
    if keep:
        idx = [list(old["names"]).index(n) for n in keep]
        M[: len(keep), : len(keep)] = np.asarray(old["matrix"], dtype=np.float64)[np.ix_(idx, idx)]
    M[len(keep):, len(keep):] = matrix
    return {"names": all_names, "matrix": M.tolist()}


def cmd_intrinsics(args: argparse.Namespace) -> int:
    from .intrinsics import IntrinsicsConfig
    from .pipeline import calibrate_folder, calibration_block
    from .report import write_intrinsics_report
    from .targets import load_target

    target = load_target(args.target)
    rig = load_rig(args.rig) if args.rig else None
    out = check_output(args.out, args.rig, args.target)
    report_dir = Path(args.report) if args.report else out.parent / f"{out.stem}_{args.camera}_intrinsics_report"
    if report_dir.exists() and not report_dir.is_dir():
        raise InputError("report path exists and is not a folder", source=report_dir)
    result, missing = calibrate_folder(target, args.images, config=IntrinsicsConfig(model=args.model),
                                       progress=not args.quiet)
    block = calibration_block(result, target=target, images=args.images, images_not_found=missing)
    old = rig.cameras.get(args.camera) if rig else None
    calibration = dict(old.calibration) if old else {}
    calibration["intrinsics"] = block
    calibration["covariance"] = _merge_covariance(calibration.get("covariance"), result.param_names,
                                                  result.covariance)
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
    s = result.std
    c = result.camera
    print(f"camera '{args.camera}' ({c.model}, {c.width}x{c.height}): fx {c.fx:.3f} +- {s['fx']:.3f}, "
          f"fy {c.fy:.3f} +- {s['fy']:.3f}, cx {c.cx:.3f} +- {s['cx']:.3f}, cy {c.cy:.3f} +- {s['cy']:.3f} px")
    print(f"distortion estimated: {', '.join(result.distortion_terms) or 'none'}; "
          f"dist = {np.round(c.dist, 6).tolist()}")
    print(f"rms {result.rms_px:.3f} px over {len(result.views_used)} views; coverage "
          f"{100 * result.coverage_fraction:.0f} % of the image")
    if result.cross_validation:
        cv = result.cross_validation
        print(f"cross-validation diff (two halves of the views): median {cv['median_px']:.3f} px, "
              f"p95 {cv['p95_px']:.3f} px")
    for name, reason in sorted(missing.items()):
        print(f"no target: {name}: {reason}")
    for name, reason in sorted(result.views_rejected.items()):
        print(f"rejected: {name}: {reason}")
    print(f"wrote {out} and the report {page}")
    return 0


def register(cli) -> None:
    """Entry point of the ``anyview.commands`` group for the calib package."""
    from . import export
    export.register(cli)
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
                   help="camera model (default opencv; its distortion terms are selected from the data)")
    p.add_argument("--report", help="report folder (default: beside --out)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
