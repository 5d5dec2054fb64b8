#!/usr/bin/env bash
# Wrist-camera poses from a joint log: where was the wrist camera at every logged instant?
# Uses the shipped rig (../franka_rig.yaml) and joint log (../joint_log.csv); README.md explains each step.
# Usage: bash run.sh [OUT]   (default OUT: ./out; needs `anyview` of the project's venv)
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
RIG="$HERE/../franka_rig.yaml"
LOG="$HERE/../joint_log.csv"
OUT="${1:-out}"
mkdir -p "$OUT"

# 1. T_world_cam of the wrist camera at each row of the log (FK of panda_hand, then T_link_cam),
#    in TUM format: one line "t x y z qx qy qz qw" per row.
anyview rig wrist-poses --rig "$RIG" --camera wrist --joints "$LOG" --out "$OUT/wrist.tum"

# 2. The same poses as the model sees them: 8 x 8 token-aligned Pluecker rays per row at 256 x 256.
anyview rig rays --rig "$RIG" --camera wrist --joints "$LOG" --image-size 256 --out "$OUT/wrist_rays.npy"

# 3. A picture: the robot at the logged poses, the wrist camera's frustum at each, the fixed camera.
anyview rig show --rig "$RIG" --joints "$LOG" --out "$OUT/picture"

echo "poses: $OUT/wrist.tum; rays: $OUT/wrist_rays.npy; picture: $OUT/picture/rig.png"
