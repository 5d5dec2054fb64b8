"""Camera batteries (episodes.batteries): geometry recovered from the cameras themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from episodes.batteries import WORKSPACE_CENTRE, BatteryConfig, battery, look_at, pinhole_for_fov, rig_groups, \
    save_battery
from rigtools.cli import main
from rigtools.errors import InputError
from rigtools.rig import load_rig
from clitools import assert_one_line_error, run_cli  # noqa: E402

CFG = BatteryConfig()
TASK = "PickCube-v1"
CENTRE = np.array(WORKSPACE_CENTRE[TASK])
# the look-at target is jittered by up to target_jitter per axis in x, y and half of it in z
MAX_TARGET_OFFSET = CFG.target_jitter_m * math.sqrt(1 + 1 + 0.25)


def orbit_of(T_world_cam, centre=CENTRE):
    """(azimuth deg, elevation deg, radius m) of the camera centre around ``centre``."""
    v = T_world_cam[:3, 3] - centre
    r = float(np.linalg.norm(v))
    return math.degrees(math.atan2(v[1], v[0])), math.degrees(math.asin(v[2] / r)), r


def fov_of(camera):
    """Full horizontal field of view from K."""
    return math.degrees(2 * math.atan(0.5 * camera.width / camera.K[0, 0]))


def axis_distance(T_world_cam, p):
    """Distance of point ``p`` from the optical axis, and its depth along it."""
    c, z = T_world_cam[:3, 3], T_world_cam[:3, 2]
    v = p - c
    depth = float(v @ z)
    return float(np.linalg.norm(v - depth * z)), depth


@pytest.fixture(scope="module")
def test_battery():
    return battery("test", task=TASK)


def test_test_battery_has_17_cameras_in_five_groups(test_battery):
    cams, groups = test_battery
    assert len(cams) == 17
    assert {g: len(v) for g, v in groups.items()} == {"seen-azimuth": 4, "edge-azimuth": 4, "far-azimuth": 4,
                                                        "changed-fov": 4, "canonical": 1}
    assert sorted(n for v in groups.values() for n in v) == sorted(cams)
    for g, names in groups.items():
        for n in names:
            assert cams[n].calibration["group"] == g
            assert not cams[n].is_mounted


def test_every_camera_looks_at_the_workspace_centre(test_battery):
    cams, _ = test_battery
    for name, rc in cams.items():
        T = rc.T_world_cam
        dist, depth = axis_distance(T, CENTRE)
        assert depth > 0.5, name  # in front, at about the orbit radius
        assert dist <= MAX_TARGET_OFFSET + 1e-12, name
        # image up (-y) points up in the world
        assert -T[:3, 1] @ [0, 0, 1] > 0, name
        assert rc.camera.width == rc.camera.height == CFG.size_px


def test_battery_azimuths_elevations_and_fovs(test_battery):
    cams, groups = test_battery
    seen_el = (20.0, 36.0)  # PickCube-v1's seen elevations
    for g, names in groups.items():
        for n in names:
            az, el, r = orbit_of(cams[n].T_world_cam)
            fov = fov_of(cams[n].camera)
            assert az == pytest.approx(cams[n].calibration["azimuth_deg"], abs=1e-9)
            if g == "canonical":
                assert (az, el, r) == pytest.approx((0.0, 30.0, 1.05), abs=1e-9)
                assert fov == pytest.approx(45.0, abs=1e-9)
                continue
            assert CFG.radius_m[0] <= r <= CFG.radius_m[1]
            assert seen_el[0] <= el <= seen_el[1], (n, el)
            outside = abs(az) - 90.0
            if g in ("seen-azimuth", "changed-fov"):
                assert outside <= -10.0, (n, az)
            elif g == "edge-azimuth":
                assert 1.0 <= outside <= 15.0, (n, az)
            elif g == "far-azimuth":
                assert 31.0 <= outside <= 61.0, (n, az)
            if g == "changed-fov":
                assert 26.0 <= fov <= 32.0, (n, fov)
            else:
                assert 40.0 <= fov <= 50.0, (n, fov)
    # out-of-range cameras on both sides of the training range
    for g in ("edge-azimuth", "far-azimuth"):
        signs = {np.sign(orbit_of(cams[n].T_world_cam)[0]) for n in groups[g]}
        assert signs == {-1.0, 1.0}


def test_training_cameras_stay_in_the_training_range():
    cams, groups = battery("train", task=TASK, n=50, seed=3)
    assert groups == {"train": [f"train{i:02d}" for i in range(50)]}
    az, el, fov = [], [], []
    for rc in cams.values():
        a, e, _ = orbit_of(rc.T_world_cam)
        az.append(a)
        el.append(e)
        fov.append(fov_of(rc.camera))
    assert min(az) >= -90 and max(az) <= 90
    assert min(el) >= 5 and max(el) <= 50
    assert min(fov) >= 40 and max(fov) <= 50
    assert min(az) < -45 and max(az) > 45  # spread over the range, not one spot


def test_batteries_are_deterministic_in_the_seed():
    a, _ = battery("train", n=3, seed=5)
    b, _ = battery("train", n=3, seed=5)
    c, _ = battery("train", n=3, seed=6)
    for n in a:
        assert np.array_equal(a[n].T_world_cam, b[n].T_world_cam)
    assert not np.array_equal(a["train00"].T_world_cam, c["train00"].T_world_cam)


def test_workspace_centre_follows_the_task():
    cams, _ = battery("canonical", task="PegInsertionSide-v1")
    centre = np.array(WORKSPACE_CENTRE["PegInsertionSide-v1"])
    assert list(cams) == ["canonical"]
    assert orbit_of(cams["canonical"].T_world_cam, centre) == pytest.approx((0.0, 30.0, 1.05), abs=1e-9)


def test_written_rig_loads_with_its_groups(tmp_path, test_battery):
    cams, groups = test_battery
    path = tmp_path / "battery.yaml"
    save_battery(path, cams, groups)
    rig = load_rig(path)
    assert list(rig.cameras) == list(cams)
    for n, rc in cams.items():
        assert rig.cameras[n].camera == rc.camera
        np.testing.assert_allclose(rig.cameras[n].T_world_cam, rc.T_world_cam, atol=1e-12)
    by_camera = rig_groups(path, rig.cameras)
    assert by_camera == {n: g for g, names in groups.items() for n in names}
    assert yaml.safe_load(path.read_text())["groups"] == groups


def test_rig_groups_defaults_to_the_camera_name(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text("version: 1\ngroups: {side: [a]}\n")
    assert rig_groups(path, ["a", "b"]) == {"a": "side", "b": "b"}
    path.write_text("version: 1\ngroups: [a, b]\n")
    with pytest.raises(InputError, match="groups"):
        rig_groups(path, ["a"])


def test_wrist_camera_is_mounted_on_the_hand(tmp_path):
    cams, groups = battery("canonical", wrist=True)
    assert groups["wrist"] == ["wrist"]
    w = cams["wrist"]
    assert w.is_mounted and w.mount == "panda_hand" and w.T_world_cam is None
    np.testing.assert_allclose(w.T_link_cam[:3, 3], [0.06, 0.0, 0.01])
    path = tmp_path / "rig.yaml"
    save_battery(path, cams, groups)
    rig = load_rig(path)  # checks that panda_hand is a link of the robot
    assert rig.cameras["wrist"].mount == "panda_hand"
    assert rig.T_world_cam("wrist", np.zeros(7)).shape == (4, 4)


def test_look_at_and_pinhole_for_fov_hand_values():
    T = look_at(np.array([1.0, 0, 0]), np.zeros(3))
    # looking along -x with z up: z_cv = -x, x_cv = z_cv x up = +y (image right), y_cv = z_cv x x_cv = -z
    np.testing.assert_allclose(T[:3, :3], [[0, 0, -1], [1, 0, 0], [0, -1, 0]], atol=1e-15)
    with pytest.raises(ValueError, match="parallel"):
        look_at(np.array([0.0, 0, 1]), np.zeros(3))
    cam = pinhole_for_fov(90.0, 100)
    assert cam.K[0, 0] == pytest.approx(50.0) and cam.K[0, 2] == 49.5


def test_bad_battery_kind_and_task():
    with pytest.raises(InputError, match="unknown task"):
        battery("test", task="OpenDoor-v1")
    with pytest.raises(InputError, match="unknown battery kind"):
        battery("side")
    with pytest.raises(InputError, match="--n"):
        battery("train", n=0)


# ---- anyview data cameras ---------------------------------------------------------------------

def test_cli_writes_the_test_battery(tmp_path, capsys):
    out = tmp_path / "battery.yaml"
    rc, stdout, err = run_cli(["data", "cameras", "--kind", "test", "--out", out], capsys)
    assert rc == 0, err
    assert "17 cameras" in stdout
    rig = load_rig(out)
    assert len(rig.cameras) == 17
    assert set(rig_groups(out, rig.cameras).values()) == {"seen-azimuth", "edge-azimuth", "far-azimuth",
                                                         "changed-fov", "canonical"}


def test_cli_bad_task_is_one_line(tmp_path, capsys):
    out = tmp_path / "battery.yaml"
    rc, _, err = run_cli(["data", "cameras", "--kind", "test", "--task", "OpenDoor-v1", "--out", out], capsys)
    assert_one_line_error(rc, err, "--task", "OpenDoor-v1")
    assert list(tmp_path.iterdir()) == []


def test_cli_bad_kind_is_one_line(tmp_path, capsys):
    rc, _, err = run_cli(["data", "cameras", "--kind", "side", "--out", tmp_path / "b.yaml"], capsys)
    assert_one_line_error(rc, err, "--kind")


def test_training_battery_can_carry_the_canonical_camera():
    cams, groups = battery("train", task=TASK, n=3, canonical=True)
    assert groups == {"train": ["train00", "train01", "train02"], "canonical": ["canonical"]}
    assert orbit_of(cams["canonical"].T_world_cam) == pytest.approx((0.0, 30.0, 1.05), abs=1e-9)
    assert "canonical" not in battery("train", task=TASK, n=3)[0]


def test_cli_size_px_gives_the_same_rays_as_a_stretched_256_battery(tmp_path, capsys):
    # A 128 px battery is the 256 px one resized (CONTRACT resize: fx' = s fx, cx' = s (cx + 0.5) - 0.5):
    # same poses, and every 128 px pixel centre's ray equals the 256 px camera's ray at that point.
    big, small = tmp_path / "b256.yaml", tmp_path / "b128.yaml"
    assert run_cli(["data", "cameras", "--kind", "test", "--out", big], capsys)[0] == 0
    assert run_cli(["data", "cameras", "--kind", "test", "--size-px", "128", "--out", small], capsys)[0] == 0
    rb, rs = load_rig(big), load_rig(small)
    assert list(rb.cameras) == list(rs.cameras)
    for name, cb in rb.cameras.items():
        cs = rs.cameras[name]
        assert cs.camera.width == cs.camera.height == 128
        np.testing.assert_allclose(cs.T_world_cam, cb.T_world_cam, atol=0)
        uv = np.array([[0.0, 0.0], [63.5, 63.5], [127.0, 10.0]])
        uv_big = (uv + 0.5) * 2 - 0.5
        np.testing.assert_allclose(cs.camera.unproject(uv), cb.camera.unproject(uv_big), atol=1e-12)


def test_cli_size_px_too_small_is_one_line(tmp_path, capsys):
    rc, _, err = run_cli(["data", "cameras", "--kind", "test", "--size-px", "8", "--out", tmp_path / "b.yaml"], capsys)
    assert_one_line_error(rc, err, "--size-px")
    assert list(tmp_path.iterdir()) == []


# ---- lens variety and random wrist mounts (the pretraining's ``varied`` cameras) -------------------

def test_stretched_lens_keeps_the_horizontal_fov_and_stretches_vertically():
    from episodes.batteries import stretched_lens

    cam = stretched_lens(60.0, 128, aspect=4 / 3)
    assert cam.model == "pinhole" and fov_of(cam) == pytest.approx(60.0)
    assert cam.K[1, 1] == pytest.approx(4 / 3 * cam.K[0, 0])
    # a ray at the sensor's top edge (vertical half-angle of a 4:3 sensor) lands on the image's top row edge
    half_v = math.atan(math.tan(math.radians(30.0)) * 3 / 4)
    uv = cam.project(np.array([[0.0, -math.tan(half_v), 1.0]]))
    assert uv[0, 1] == pytest.approx(-0.5, abs=1e-9)
    assert stretched_lens(60.0, 128) == pinhole_for_fov(60.0, 128)
    d = stretched_lens(60.0, 128, aspect=16 / 9, k1=-0.1)
    assert d.model == "opencv" and d.dist.tolist() == [-0.1, 0, 0, 0, 0]


def test_varied_battery_draws_lenses_and_wrist_mounts(tmp_path):
    from episodes.batteries import random_wrist_camera

    cfg = BatteryConfig(size_px=128, aspects=(1.0, 4 / 3, 16 / 9), k1=(-0.15, 0.05), wrist_mounts=6)
    cams, groups = battery("train", n=12, seed=3, wrist=True, config=cfg)
    assert groups["wrist"] == [f"wrist{i:02d}" for i in range(6)] and "wrist" not in cams
    ratios = {round(c.camera.K[1, 1] / c.camera.K[0, 0], 6) for c in cams.values()}
    assert ratios <= {1.0, round(4 / 3, 6), round(16 / 9, 6)} and len(ratios) > 1
    k1 = [c.camera.dist[0] for c in cams.values() if c.camera.model == "opencv"]
    assert k1 and all(-0.15 <= k <= 0.05 for k in k1)
    rng = np.random.default_rng(0)
    for i in range(200):
        w = random_wrist_camera("w", rng, size_px=128, config=cfg)
        R, p = w.T_link_cam[:3, :3], w.T_link_cam[:3, 3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert 0.04 <= math.hypot(p[0], p[1]) <= 0.08 and 0.0 <= p[2] <= 0.04
        # at most 50 deg from the hand's x axis (away from the fingers' travel along y)
        assert abs(math.degrees(math.atan2(abs(p[1]), abs(p[0])))) <= 50.0 + 1e-9
        # looks forward, tilted 5-25 deg towards the hand's axis
        z = R[:, 2]
        assert math.degrees(math.acos(z[2])) == pytest.approx(w.calibration["tilt_deg"])
        assert 5.0 - 1e-9 <= w.calibration["tilt_deg"] <= 25.0 + 1e-9
        assert z[:2] @ p[:2] < 0
    path = tmp_path / "rig.yaml"
    save_battery(path, cams, groups)
    rig = load_rig(path)
    assert rig.cameras["wrist03"].mount == "panda_hand"
    assert rig.T_world_cam("wrist03", np.zeros(7)).shape == (4, 4)
