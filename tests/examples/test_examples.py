"""Every walk-through in ``examples/`` runs as a user runs it (``bash run.sh OUT``) and gives what
its README says.

The scripts call ``anyview`` and ``python`` from the PATH; here both are this interpreter with
this checkout first on ``PYTHONPATH``, so the code under test is the code that runs.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rigtools.io import read_tum
from rigtools.rig import load_rig
from rigtools.se3 import invert, rotation_angle, tum_row_from_transform

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
FOLDERS = sorted(p.parent.name for p in EXAMPLES.glob("*/run.sh"))


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """The environment of a user's shell with the project's venv active."""
    bin_dir = tmp_path_factory.mktemp("bin")
    anyview = bin_dir / "anyview"
    anyview.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m rigtools.cli "$@"\n')
    anyview.chmod(0o755)
    e = dict(os.environ)
    e["PATH"] = f"{bin_dir}{os.pathsep}{e.get('PATH', '')}"
    e["PYTHONPATH"] = os.pathsep.join([str(REPO)] + ([e["PYTHONPATH"]] if e.get("PYTHONPATH") else []))
    e["PYTHON"] = sys.executable
    return e


def run_example(name: str, out: Path, env: dict) -> str:
    proc = subprocess.run(["bash", str(EXAMPLES / name / "run.sh"), str(out)], cwd=out.parent, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{name}/run.sh failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.stdout


def commands(text: str) -> set[str]:
    """The ``anyview GROUP COMMAND`` pairs a script or README uses."""
    return set(re.findall(r"anyview ((?:calib|rig|data|model) [a-z-]+|train|sweep|eval)(?=[\s`])", text))


def test_every_example_has_a_readme_that_explains_each_command_it_runs():
    assert set(FOLDERS) == {"calibrate_new_setup", "wrist_poses", "calibration_sweep"}
    index = (EXAMPLES / "README.md").read_text()
    for name in FOLDERS:
        script = (EXAMPLES / name / "run.sh").read_text()
        readme = (EXAMPLES / name / "README.md").read_text()
        used = commands(script)
        assert used, name
        assert used <= commands(readme), f"{name}: README does not explain {used - commands(readme)}"
        assert f"{name}/" in index, f"examples/README.md does not list {name}"


def _check_calibrate_new_setup(out: Path, stdout: str) -> None:
    rig, truth = load_rig(out / "rig.yaml"), load_rig(out / "truth.yaml")
    assert set(rig.cameras) == {"wrist", "fixed"}
    for name, rc in rig.cameras.items():
        tc = truth.cameras[name]
        assert abs(rc.camera.fx / tc.camera.fx - 1) < 0.005 and abs(rc.camera.cy - tc.camera.cy) < 2.0
        assert rc.is_mounted == tc.is_mounted and rc.mount == tc.mount
        D = invert(tc.T_parent_cam) @ rc.T_parent_cam
        assert np.degrees(rotation_angle(D[:3, :3])) < 0.3, name
        assert 1e3 * np.linalg.norm(rc.T_parent_cam[:3, 3] - tc.T_parent_cam[:3, 3]) < 3.0, name
        # the reported std includes the intrinsics' uncertainty (without it: 3.5x too small here)
        std = rc.calibration["handeye"]["std"]
        std_mm = np.linalg.norm([std["tx_mm"], std["ty_mm"], std["tz_mm"]])
        assert 1e3 * np.linalg.norm(rc.T_parent_cam[:3, 3] - tc.T_parent_cam[:3, 3]) < 3 * std_mm, name
        assert rc.calibration["handeye"]["noise_model"]["intrinsics_uncertainty_included"][:4] == ["fx", "fy", "cx", "cy"]
        assert {"intrinsics", "handeye", "covariance"} <= set(rc.calibration)
    # the fixed camera again from a pose log (T_world_panda_link8 per image) instead of the joints:
    # the same session, so the same T_world_cam, std and leave-one-out error
    joints, poses = rig.cameras["fixed"], load_rig(out / "rig_from_poses.yaml").cameras["fixed"]
    hj, hp = joints.calibration["handeye"], poses.calibration["handeye"]
    assert hp["pose_format"] == "xyzq" and hp["poses"].endswith("poses.csv") and "pose_format" not in hj
    # from joints the arm's joint offsets are one more candidate (calib.handeye.KINEMATIC), which can change
    # which candidates tie with the best: the same T within its reported std; from the pose log the rest is
    # the same selection as before (every other candidate's leave-one-out the same)
    assert "reprojection + joint offsets" in hj["estimator_selection"]["leave_one_out_rms_px"]
    assert "reprojection + joint offsets" not in hp["estimator_selection"]["leave_one_out_rms_px"]
    for k, v in hp["estimator_selection"]["leave_one_out_rms_px"].items():
        if k != "tied mean":
            assert abs(hj["estimator_selection"]["leave_one_out_rms_px"][k] - v) < 1e-4, k
    D = invert(poses.T_world_cam) @ joints.T_world_cam
    std = hj["std"]
    assert np.degrees(rotation_angle(D[:3, :3])) < max(std["rx_deg"], std["ry_deg"], std["rz_deg"])
    assert 1e3 * np.linalg.norm(D[:3, 3]) < np.linalg.norm([std["tx_mm"], std["ty_mm"], std["tz_mm"]])
    for report in ("rig_3_wrist_wrist_handeye_report", "rig_fixed_handeye_report"):
        assert (out / report / "rig.png").stat().st_size > 20_000
        assert 'src="rig.png"' in (out / report / "index.html").read_text()
    assert (out / "picture" / "rig.png").stat().st_size > 20_000
    for fmt in ("opencv", "ros"):
        assert {p.name for p in (out / f"export_{fmt}").iterdir()} >= {"wrist.yaml", "fixed.yaml"}


def _check_wrist_poses(out: Path, stdout: str) -> None:
    rig = load_rig(EXAMPLES / "franka_rig.yaml")
    log = list(csv.DictReader(open(EXAMPLES / "joint_log.csv")))
    t, rows = read_tum(out / "wrist.tum")
    q = np.array([[float(r[f"panda_joint{i}"]) for i in range(1, 8)] for r in log])
    np.testing.assert_allclose(t, [float(r["t"]) for r in log])
    expected = tum_row_from_transform(rig.T_world_cam("wrist", q))
    sign = np.sign(np.sum(rows[:, 3:] * expected[:, 3:], axis=1, keepdims=True))    # q and -q: one rotation
    np.testing.assert_allclose(rows[:, :3], expected[:, :3], atol=1e-9)
    np.testing.assert_allclose(rows[:, 3:] * sign, expected[:, 3:], atol=1e-9)
    rays = np.load(out / "wrist_rays.npy")
    assert rays.shape == (len(log), 64, 6) and rays.dtype == np.float32
    assert (out / "picture" / "rig.png").stat().st_size > 20_000


def _check_calibration_sweep(out: Path, stdout: str) -> None:
    rows = list(csv.DictReader(open(out / "sweep" / "sweep.csv")))
    assert list(rows[0]) == ["kind", "magnitude", "seed", "mae", "tau_a"]
    assert {(r["kind"], float(r["magnitude"])) for r in rows} == {
        ("rot_deg", m) for m in (0, 2, 5)} | {("trans_mm", m) for m in (0, 10, 30)}
    assert len(rows) == 12 and all(np.isfinite(float(r["mae"])) for r in rows)
    zero = {float(r["mae"]) for r in rows if float(r["magnitude"]) == 0}
    assert len(zero) == 1                                                   # magnitude 0: the plain evaluation
    assert any(float(r["mae"]) not in zero for r in rows if r["kind"] == "rot_deg")   # the rays matter
    assert (out / "sweep" / "sweep.png").stat().st_size > 10_000


CHECKS = {"calibrate_new_setup": _check_calibrate_new_setup, "wrist_poses": _check_wrist_poses,
          "calibration_sweep": _check_calibration_sweep}


@pytest.mark.parametrize("name", FOLDERS)
def test_example_runs(name, env, tmp_path):
    out = tmp_path / "out"
    stdout = run_example(name, out, env)
    CHECKS[name](out, stdout)
