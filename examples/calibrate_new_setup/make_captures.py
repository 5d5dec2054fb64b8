"""Stand-in captures for the walk-through: what you would record on a real Franka setup.

A real session gives you images of a calibration board and the robot's joint angles at each
image. This script renders them for a simulated setup whose answer is known, so the walk-through
runs anywhere and you can check what the calibration finds against the truth:

    OUT/target.yaml                  the board (an AprilGrid, Kalibr's format)
    OUT/wrist_intrinsics/*.png       the board waved in front of the wrist camera
    OUT/fixed_intrinsics/*.png       ... and in front of the fixed camera
    OUT/wrist_handeye/images/*.png   the board on the table, seen by the wrist camera while the
    OUT/wrist_handeye/captures.csv   robot moves: column image + panda_joint1..7 (radians)
    OUT/fixed_handeye/images/*.png   the board on the flange (panda_link8), seen by the fixed
    OUT/fixed_handeye/captures.csv   camera while the robot moves
    OUT/fixed_handeye/poses.csv      the same fixed-camera session as a pose log: T_world_panda_link8
                                     per image (image,x,y,z,qx,qy,qz,qw, as a ROS tf logger writes it)
    OUT/truth.yaml                   the simulated cameras as a rig file (to compare against)

Usage: python make_captures.py OUT [--views N] [--captures N]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from calib.synthetic import (default_handeye_geometry, synthetic_handeye_session, synthetic_intrinsics_session,
                             write_handeye_session, write_session)
from calib.render import RenderSettings
from calib.targets import AprilGrid, target_to_dict
from rigtools.camera import Camera
from rigtools.robot import load_robot
from rigtools.se3 import tum_row_from_transform
from rigtools.rig import Rig, RigCamera, save_rig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="output folder (created)")
    parser.add_argument("--views", type=int, default=8, help="intrinsics images per camera (default 8)")
    parser.add_argument("--captures", type=int, default=10, help="hand-eye captures per camera (default 10)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    board = AprilGrid(6, 6, 0.04, 0.3)        # 6 x 6 tags of 4 cm, gaps 30 % of a tag
    (out / "target.yaml").write_text(yaml.safe_dump(target_to_dict(board), sort_keys=False))
    # Two 640 x 480 cameras with some lens distortion: a wrist camera on the flange, a fixed one.
    wrist = Camera(640, 480, "opencv", [[524.0, 0, 320.6], [0, 526.0, 239.2], [0, 0, 1]],
                   [-0.08, 0.03, 0.0008, -0.0004, 0.0])
    fixed = Camera(640, 480, "opencv", [[600.0, 0, 318.4], [0, 602.0, 240.8], [0, 0, 1]],
                   [-0.05, 0.02, -0.0005, 0.0003, 0.0])
    truth = {}
    for k, (name, cam, mode) in enumerate((("wrist", wrist, "eye-in-hand"), ("fixed", fixed, "eye-to-hand"))):
        views = synthetic_intrinsics_session(board, cam, args.views, seed=10 + k, settings=RenderSettings(supersample=2))
        write_session(views, out / f"{name}_intrinsics")
        T, _ = default_handeye_geometry(board, mode)   # T_link_cam (wrist) or T_world_cam (fixed)
        session = synthetic_handeye_session(board, cam, mode=mode, n_captures=args.captures, seed=20 + k, T=T)
        write_handeye_session(session, out / f"{name}_handeye")
        if mode == "eye-to-hand":
            # what a pose logger records instead of the joints: the flange pose in the base
            # (tf panda_link0 -> panda_link8), FK of the same logged joints: one session, two logs
            T_world_link = load_robot().fk(session.q_logged, "panda_link8")
            rows = ["image,x,y,z,qx,qy,qz,qw"]
            rows += [v.name + "," + ",".join(repr(float(x)) for x in tum_row_from_transform(M))
                     for v, M in zip(session.views, T_world_link)]
            (out / f"{name}_handeye" / "poses.csv").write_text("\n".join(rows) + "\n")
        truth[name] = (RigCamera(name, cam, mount="panda_link8", T_link_cam=T) if mode == "eye-in-hand"
                       else RigCamera(name, cam, T_world_cam=T))
        print(f"{name}: {args.views} intrinsics images, {args.captures} hand-eye captures ({mode})")
    save_rig(Rig(truth, urdf="builtin:franka_panda"), out / "truth.yaml")
    print(f"wrote the captures and truth.yaml to {out}")


if __name__ == "__main__":
    main()
