#!/usr/bin/env bash
# Calibrating a new Franka setup: a wrist camera (on panda_link8) and a fixed camera.
# Every step is an `anyview` command; README.md in this folder explains each one.
# Usage: bash run.sh [OUT]   (default OUT: ./out; needs `anyview` and `python` of the project's venv)
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OUT="${1:-out}"
PYTHON="${PYTHON:-python}"
mkdir -p "$OUT"
cd "$OUT"

# 0. Stand-in captures of a simulated setup (on a real rig you record these; see README.md).
"$PYTHON" "$HERE/make_captures.py" . --views 8 --captures 10

# 1. Intrinsics of each camera from images of the board. The second call starts from the first
#    rig file (--rig), so the result holds both cameras; a command never overwrites its input.
anyview calib intrinsics --target target.yaml --images wrist_intrinsics --camera wrist --out rig_1_wrist.yaml --quiet
anyview calib intrinsics --target target.yaml --images fixed_intrinsics --camera fixed --rig rig_1_wrist.yaml \
    --out rig_2_fixed.yaml --quiet

# 2. Hand-eye from joint logs: the wrist camera rides on panda_link8 and looks at a board on the
#    table (eye-in-hand); the fixed camera looks at a board carried by panda_link8 (eye-to-hand).
anyview calib handeye --rig rig_2_fixed.yaml --camera wrist --mode eye-in-hand --target target.yaml \
    --captures wrist_handeye/captures.csv --images wrist_handeye/images --link panda_link8 --out rig_3_wrist.yaml --quiet
anyview calib handeye --rig rig_3_wrist.yaml --camera fixed --mode eye-to-hand --target target.yaml \
    --captures fixed_handeye/captures.csv --images fixed_handeye/images --link panda_link8 --out rig.yaml --quiet

# 2b. The same fixed-camera session from a pose log instead of joints: T_world_panda_link8 per
#     image (image,x,y,z,qx,qy,qz,qw). Gives the same T_world_cam as the joints.
anyview calib handeye --rig rig_3_wrist.yaml --camera fixed --mode eye-to-hand --target target.yaml \
    --poses fixed_handeye/poses.csv --pose-format xyzq --images fixed_handeye/images --link panda_link8 \
    --out rig_from_poses.yaml --quiet

# 3. Look at the result: robot, camera frustums and the board in 3D (picture/rig.png).
anyview rig show --rig rig.yaml --out picture

# 4. Export for other tools: OpenCV YAML files and ROS camera_info files.
anyview rig export --rig rig.yaml --format opencv --out export_opencv
anyview rig export --rig rig.yaml --format ros --out export_ros

echo "calibrated rig: $OUT/rig.yaml; reports: $OUT/rig_*_report/index.html; picture: $OUT/picture/rig.png"
