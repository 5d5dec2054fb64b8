"""``anyview rig ...`` commands of the shared package: wrist poses, rays, perturbation."""

from __future__ import annotations

import argparse

import numpy as np

from .errors import InputError
from .io import check_output, format_tum, save_npy_atomic, write_text_atomic
from .logs import CONTINUOUS_LOG_MAX_STEP_S, MAX_TIME_S, read_joint_log, read_joint_table
from .perturb import Perturbation, perturb_rig
from .rig import Rig, load_rig, save_rig

GROUP_HELP = "Rig geometry: camera poses, rays, calibration noise."


def _joint_log(rig: Rig, camera: str, path: str):
    """The joint log rows for the joints that move ``camera`` (validated against the limits)."""
    cam = rig.camera(camera)
    if not cam.is_mounted:  # a fixed camera needs no joints: one (identical) pose per row
        return read_joint_table(path, joint_names=[])
    robot = rig.robot()
    return read_joint_table(path, joint_names=robot.joint_names(cam.mount), limits=robot.joint_limits(cam.mount))


MAX_IMAGE_SIZE_PX = 8192    # a model input side: 65,536 tokens per frame already (the 4B reads 256-1024 px)


def cmd_wrist_poses(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig)
    out = check_output(args.out, args.rig, args.joints)
    cam = rig.camera(args.camera)
    if cam.mount is None:
        raise InputError(f"camera '{args.camera}' is fixed (it has T_world_cam), not mounted; wrist-poses needs "
                         "a camera with mount + T_link_cam", source=args.rig)
    if not abs(args.time_offset) < MAX_TIME_S:                                   # NaN fails too
        raise InputError(f"--time-offset must be a number of seconds below {MAX_TIME_S:.0e}, got {args.time_offset}")
    robot = rig.robot()
    # a trajectory, matched to images by time: a log in ms would put its rows 1000x too far apart
    log = read_joint_log(args.joints, joint_names=robot.joint_names(cam.mount), limits=robot.joint_limits(cam.mount),
                         max_median_step_s=CONTINUOUS_LOG_MAX_STEP_S)
    T_world_cam = rig.T_world_cam(args.camera, log.q)  # (N, 4, 4)
    # the pose of joint row t (robot clock) is the camera's at t + offset (camera clock)
    write_text_atomic(out, format_tum(log.t_s + args.time_offset, T_world_cam, t_ref_s=log.t_ref_s))
    shift = f", times shifted by {args.time_offset:+g} s to the camera's clock" if args.time_offset else ""
    print(f"wrote {len(log)} poses of T_world_cam for '{args.camera}' (mount {cam.mount}){shift} to {out}")
    return 0


def cmd_rays(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig)
    out = check_output(args.out, args.rig, args.joints)
    from .rays import TOKEN_STRIDE_PX, camera_token_rays  # torch: imported only by the command that needs it

    if not 0 < args.image_size <= MAX_IMAGE_SIZE_PX or args.image_size % TOKEN_STRIDE_PX:
        raise InputError(f"--image-size must be a positive multiple of {TOKEN_STRIDE_PX} up to {MAX_IMAGE_SIZE_PX}, "
                         f"got {args.image_size}")
    cam = rig.camera(args.camera)
    if args.joints is not None:
        T_world_cam = rig.T_world_cam(args.camera, _joint_log(rig, args.camera, args.joints).q)
    elif cam.is_mounted:
        raise InputError(f"camera '{args.camera}' is mounted on {cam.mount}: give --joints LOG.csv for its poses",
                         source=args.rig)
    else:
        T_world_cam = rig.T_world_cam(args.camera)
    size = (args.image_size, args.image_size)
    try:
        rays = camera_token_rays(cam.camera, T_world_cam, image_size=size).numpy()
    except ValueError as exc:
        raise InputError(str(exc), source=args.rig, camera=args.camera, key="dist") from None
    save_npy_atomic(out, rays.astype(np.float32))
    print(f"wrote rays {tuple(rays.shape)} (d, m) float32 for '{args.camera}' to {out}")
    return 0


def cmd_perturb(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    rig = load_rig(args.rig)
    out = check_output(args.out, args.rig)
    cameras = None if args.camera is None else [rig.camera(args.camera).name]
    try:
        p = None if args.from_covariance else Perturbation(rot_deg=args.rot_deg, trans_mm=args.trans_mm,
                                                           focal_pct=args.focal_pct,
                                                           principal_px=args.principal_px, mode=args.mode)
        if args.from_covariance and args.scale < 0:
            raise ValueError(f"--scale must be >= 0, got {args.scale}")
        new = perturb_rig(rig, seed=args.seed, perturbation=p, from_covariance=args.from_covariance,
                          scale=args.scale, cameras=cameras)
    except InputError:
        raise
    except ValueError as exc:
        # name the flag, not the field: rot_deg -> --rot-deg
        msg = str(exc)
        for field in ("rot_deg", "trans_mm", "focal_pct", "principal_px"):
            msg = msg.replace(field, "--" + field.replace("_", "-"))
        raise InputError(msg, source=args.rig) from None
    for name in cameras or list(rig.cameras):
        # in memory (a sweep) such a camera is usable; written, no reader takes it back (rig.camera_from_file)
        cam = new.cameras[name].camera
        if cam.principal_point_problem() is not None:
            how = (f"--scale {args.scale:g}'s sample" if args.from_covariance else f"--principal-px {args.principal_px:g}")
            raise InputError(f"{how} moves the principal point to ({cam.K[0, 2]:g}, {cam.K[1, 2]:g}), outside the "
                             f"{cam.width}x{cam.height} image: a rig no command reads back", source=args.rig,
                             camera=name)
    save_rig(new, out)
    print(f"wrote perturbed rig ({', '.join(cameras or list(rig.cameras))}; seed {args.seed}) to {out}")
    return 0


def register(cli) -> None:
    """Entry point of the ``anyview.commands`` group: the ``rig`` commands."""
    p = cli.command("wrist-poses", group="rig", group_help=GROUP_HELP, handler=cmd_wrist_poses,
                    help="Write the world pose of a mounted camera for every row of a joint log (TUM format).",
                    example="anyview rig wrist-poses --rig rig.yaml --camera wrist --joints log.csv --out wrist.tum")
    p.add_argument("--rig", required=True, help="rig file (YAML)")
    p.add_argument("--camera", required=True, help="name of a mounted camera in the rig")
    p.add_argument("--joints", required=True, help="joint log CSV: column t (s) and one column per joint; a "
                   "continuous log (rows a median 0.5 s apart or less; a capture CSV, with a column image, any rate)")
    p.add_argument("--out", required=True, help="output TUM file: 't x y z qx qy qz qw' per row (T_world_cam)")
    p.add_argument("--time-offset", type=float, default=0.0, metavar="S",
                   help="camera clock minus robot clock, seconds (default 0): each pose is written at the joint "
                        "row's time + S, in the camera's clock. E.g. with --time-offset 0.04 the row t = 10.000 is "
                        "written as 10.040, the time stamp of the image taken at that pose")

    p = cli.command("rays", group="rig", group_help=GROUP_HELP, handler=cmd_rays,
                    help="Write the token-aligned Plücker rays (d, m) of a camera as float32 .npy: (N, 6) "
                         "for a fixed camera, (T, N, 6) with --joints.",
                    example="anyview rig rays --rig rig.yaml --camera fixed --image-size 256 --out rays.npy")
    p.add_argument("--rig", required=True, help="rig file (YAML)")
    p.add_argument("--camera", required=True, help="camera name")
    p.add_argument("--joints", help="joint log CSV; gives one set of rays per row")
    p.add_argument("--image-size", type=int, default=256, help="model input size in pixels, square (default 256)")
    p.add_argument("--out", required=True, help="output .npy file")

    p = cli.command("perturb", group="rig", group_help=GROUP_HELP, handler=cmd_perturb,
                    help="Write a copy of a rig with calibration noise of exact magnitude (or Gaussian, or drawn "
                         "from the calibration covariance). Same seed, same output.",
                    example="anyview rig perturb --rig rig.yaml --out noisy.yaml --rot-deg 1 --trans-mm 5 --seed 3")
    p.add_argument("--rig", required=True, help="rig file (YAML)")
    p.add_argument("--out", required=True, help="output rig file")
    p.add_argument("--camera", help="perturb only this camera (default: all)")
    p.add_argument("--rot-deg", type=float, default=0.0, help="rotation about the camera centre, degrees")
    p.add_argument("--trans-mm", type=float, default=0.0, help="displacement of the camera centre, mm")
    p.add_argument("--focal-pct", type=float, default=0.0, help="scale fx and fy by (1 +- X/100)")
    p.add_argument("--principal-px", type=float, default=0.0, help="shift (cx, cy) by X px")
    p.add_argument("--mode", choices=("exact", "gaussian"), default="exact",
                   help="exact: magnitudes in random directions; gaussian: the options are standard deviations")
    p.add_argument("--from-covariance", action="store_true",
                   help="sample from each camera's calibration.covariance instead")
    p.add_argument("--scale", type=float, default=1.0, help="standard deviations for --from-covariance")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
