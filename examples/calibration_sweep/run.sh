#!/usr/bin/env bash
# A calibration-error sweep: how much does a reward model's error grow when the camera
# calibration is off by X degrees or Y millimetres? README.md in this folder explains each step.
# Usage: bash run.sh [OUT]   (default OUT: ./out; needs `anyview` and `python` of the project's venv)
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OUT="${1:-out}"
PYTHON="${PYTHON:-python}"
mkdir -p "$OUT"
cd "$OUT"

# 0. A tiny stand-in dataset (two cameras, 11 short episodes); yours comes from `anyview data sim`
#    or `anyview data import-folder`.
"$PYTHON" "$HERE/make_data.py" data

# 1. A tiny geometry-aware model (P1: rays in the patches and in attention, both views jointly),
#    trained for a few steps so that its ray encoder is no longer zero: a reward model to sweep.
cat > train.yaml <<'YAML'
image_size: 64        # the stand-in episodes are 64 x 64
frames_per_step: 8
eval_every: 5
save_every: 5
YAML
anyview train --data data --preset p1 --backbone tiny --steps 10 --config train.yaml --out run

# 2. The sweep: every camera's pose is rotated by exactly 0, 2 and 5 degrees (and moved by 0, 10
#    and 30 mm) in random directions, 2 directions each; the rays are recomputed from the wrong
#    calibration and the test split evaluated again.
anyview sweep --checkpoint run/best --data data --out sweep --rot-deg 0,2,5 --trans-mm 0,10,30 --seeds 2

echo "sweep table: $OUT/sweep/sweep.csv; plot: $OUT/sweep/sweep.png"
