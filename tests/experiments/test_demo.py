"""The reduced demo (``anyview demo --quick``) end to end, as CI runs it."""

from __future__ import annotations

import json
import math
import re

import pytest
import yaml

from rigtools.cli import main

pytest.importorskip("mani_skill")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    return out


def test_report_shows_every_stage(demo):
    report = json.loads((demo / "report.json").read_text())
    stages = report["stages"]
    assert list(stages) == ["intrinsics", "handeye", "wrist_poses", "data", "train", "eval", "sweep", "report"]
    assert list(stages["intrinsics"]["cameras"]) == ["wrist", "fixed"]          # the two lenses
    for cam in ("wrist", "fixed"):
        assert abs(stages["intrinsics"]["cameras"][cam]["fx_error_pct"]) < 0.5
    assert list(stages["handeye"]["cameras"]) == ["wrist", "fixed0", "fixed1"]  # each placement calibrated
    for cam, he in stages["handeye"]["cameras"].items():
        assert he["translation_error_mm"] < 5.0 and he["rotation_error_deg"] < 0.5, cam
    assert stages["wrist_poses"]["poses"] == 21
    assert sum(stages["data"]["episodes"].values()) == 8 and stages["data"]["episodes"]["test"] >= 1
    methods = stages["eval"]["methods"]
    assert list(methods) == ["R0 (1 view)", "R1 (1 view)", "R1 (2 views, avg.)", "P1 (2 views)",
                             "P1 without rays (2 views)"]
    assert all(math.isfinite(m["mae"]) and m["clips"] >= 1 for m in methods.values())
    assert all(set(m["clip_types"]) == {"normal", "reversed", "frozen", "recovery", "shuffled"}
               for m in methods.values())                                 # eval's default test mix
    assert {"constant", "clock"} <= set(stages["eval"]["baselines"])
    for key in ("p1_vs_r1_late", "p1_vs_p1_norays", "p1_vs_clock", "r1_vs_clock", "r1_late_vs_clock"):
        mae = stages["eval"][key]["overall"]["mae"]                # shaped as anyview compare writes them
        assert mae["low"] <= mae["diff"] <= mae["high"]
    assert "normal" in stages["eval"]["p1_vs_clock"]["clip_types"]
    # every stage has its wall and CPU seconds, the report's own included (report.json is written again after it)
    assert all(st["seconds"] >= 0 and st["cpu_seconds"] >= 0 for st in stages.values()), stages["report"]
    # the episodes were rendered at the model's input size, from the calibrated cameras
    eps = [json.loads(p.read_text()) for p in (demo / "data").glob("*/episode.json")]
    assert {(c["width"], c["height"]) for ep in eps for c in ep["cameras"].values()} == {(128, 128)}
    # every execution: the wrist camera and the fixed camera at one of its placements
    assert all(sorted(ep["cameras"]) in (["fixed0", "wrist"], ["fixed1", "wrist"]) for ep in eps)
    rig = yaml.safe_load((demo / "rig.yaml").read_text())
    assert rig["cameras"]["fixed0"]["K"] == rig["cameras"]["fixed1"]["K"]        # one lens, two poses
    assert rig["cameras"]["fixed0"]["T_world_cam"] != rig["cameras"]["fixed1"]["T_world_cam"]
    kinds = {r["kind"] for r in stages["sweep"]["rows"]}
    assert kinds == {"rot_deg", "trans_mm", "covariance"}
    zero = [r for r in stages["sweep"]["rows"] if r["magnitude"] == 0]
    # magnitude 0 == plain evaluation (the sweep's clips: normal)
    assert all(r["mae"] == methods["P1 (2 views)"]["clip_types"]["normal"]["mae"] for r in zero)
    assert stages["sweep"]["clock"]["mae"] == stages["eval"]["baselines"]["clock"]["clip_types"]["normal"]["mae"]
    assert {"rot_deg", "trans_mm"} <= set(stages["sweep"]["sigma"])
    assert set(stages["sweep"]["budget"]) == kinds and all(v >= 0 for v in stages["sweep"]["budget"].values())


def test_report_html_figures_exist(demo):
    page = (demo / "report.html").read_text()
    srcs = re.findall(r"<img src='([^']+)'", page)
    assert any("residuals.png" in s for s in srcs) and any("handeye.png" in s for s in srcs)
    assert sum(s.endswith("_handeye_report/rig.png") for s in srcs) == 3    # the rig in 3D, per hand-eye session
    assert "<pre>" not in page and page.count("<table>") >= 4              # results are HTML tables
    assert "sweep/sweep.png" in srcs and any(s.startswith("eval/") for s in srcs)
    for s in srcs:
        assert (demo / s).is_file(), s
    for stage in ("Intrinsics", "Hand-eye", "Wrist poses", "Data", "Progress prediction", "sweep"):
        assert stage in page


def test_demo_refuses_a_folder_it_did_not_make(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("user data")
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a demo folder" in err[0]
    assert (tmp_path / "mine.txt").read_text() == "user data"


def test_render_camera_keeps_the_rays():
    """The 128 x 128 rendered camera has the rays of the 640 x 480 calibrated one at the model's input."""
    import numpy as np

    from experiments.demo import render_camera, true_cameras
    from rigtools.rays import camera_token_rays
    from rigtools.rig import RigCamera

    _, truth = true_cameras()
    _, cam, T = truth["fixed"]
    cov = {"names": ["rx", "fx", "fy", "cx", "cy"], "matrix": np.diag([1e-6, 0.25, 0.36, 0.16, 0.09]).tolist()}
    rc = RigCamera(name="fixed", camera=cam, T_world_cam=T, calibration={"covariance": cov, "intrinsics": {}})
    small = render_camera(rc, 128)
    assert (small.camera.width, small.camera.height) == (128, 128)
    assert np.array_equal(small.camera.dist, cam.dist) and np.array_equal(small.T_world_cam, T)
    a = camera_token_rays(cam, T, image_size=(128, 128))
    b = camera_token_rays(small.camera, T, image_size=(128, 128))
    assert np.abs(a - b).max() < 1e-9
    sx, sy = 128 / 640, 128 / 480
    M = np.array(small.calibration["covariance"]["matrix"])
    assert np.allclose(np.diag(M), [1e-6, 0.25 * sx**2, 0.36 * sy**2, 0.16 * sx**2, 0.09 * sy**2])


def test_fixed_placements_surround_the_workspace():
    """Placements: distinct poses, all looking at the workspace from 0.45-0.75 m; one placement is
    the single fixed pose of earlier demos."""
    import numpy as np

    from experiments.demo import fixed_placement, true_cameras

    np.testing.assert_allclose(fixed_placement(0, 1)[:3, 3], [1.25, 0.35, 0.55], atol=1e-12)
    _, truth = true_cameras(4)
    assert list(truth) == ["wrist", "fixed0", "fixed1", "fixed2", "fixed3"]
    centres = np.array([truth[f"fixed{k}"][2][:3, 3] for k in range(4)])
    assert np.min(np.linalg.norm(centres[:, None] - centres[None], axis=-1) + 10 * np.eye(4)) > 0.3
    for k in range(4):
        T = truth[f"fixed{k}"][2]
        to_target = np.array([0.55, 0.0, 0.12]) - T[:3, 3]
        assert np.dot(T[:3, 2], to_target / np.linalg.norm(to_target)) > 0.999   # optical axis on the workspace
        assert 0.45 <= T[2, 3] <= 0.75
