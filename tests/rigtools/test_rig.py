import numpy as np
import pytest
import yaml

from rigtools.errors import InputError
from rigtools.rig import dump_rig, load_rig, rig_from_dict, save_rig

RIG = "examples/franka_rig.yaml"


def test_round_trip_is_exact(tmp_path):
    rig = load_rig(RIG)
    out = tmp_path / "sub" / "rig.yaml"
    out.parent.mkdir()
    save_rig(rig, out)
    back = load_rig(out)
    assert list(back.cameras) == list(rig.cameras)
    for name, rc in rig.cameras.items():
        bc = back.cameras[name]
        assert bc.camera == rc.camera
        assert np.array_equal(bc.T_parent_cam, rc.T_parent_cam)
        assert bc.mount == rc.mount
    assert dump_rig(back) == dump_rig(rig)


def test_relative_urdf_path_is_rebased(tmp_path):
    from rigtools.robot import resolve_urdf
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "panda.urdf").write_text(resolve_urdf("builtin:franka_panda").read_text())
    data = yaml.safe_load(open(RIG))
    data["robot"] = {"urdf": "robots/panda.urdf"}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(data))
    rig = load_rig(tmp_path / "rig.yaml")
    assert rig.robot().path == (tmp_path / "robots" / "panda.urdf").resolve()
    (tmp_path / "out").mkdir()
    save_rig(rig, tmp_path / "out" / "rig.yaml")
    assert yaml.safe_load(open(tmp_path / "out" / "rig.yaml"))["robot"]["urdf"] == "../robots/panda.urdf"
    assert load_rig(tmp_path / "out" / "rig.yaml").robot().path == rig.robot().path


def test_unknown_calibration_keys_are_kept(tmp_path):
    data = yaml.safe_load(open(RIG))
    data["cameras"]["fixed"]["calibration"] = {"rms_px": 0.21, "future_key": {"a": [1, 2]}}
    rig = rig_from_dict(data)
    save_rig(rig, tmp_path / "r.yaml")
    assert yaml.safe_load(open(tmp_path / "r.yaml"))["cameras"]["fixed"]["calibration"]["future_key"] == {"a": [1, 2]}


def test_pinhole_without_dist_and_fisheye():
    data = yaml.safe_load(open(RIG))
    data["cameras"]["fixed"]["model"] = "pinhole"
    del data["cameras"]["fixed"]["dist"]
    data["cameras"]["wrist"]["model"] = "fisheye"
    data["cameras"]["wrist"]["dist"] = [0.01, 0.0, 0.0, 0.0]
    rig = rig_from_dict(data)
    assert rig.cameras["fixed"].camera.model == "pinhole" and len(rig.cameras["fixed"].camera.dist) == 0


def mutate(path, fn):
    data = yaml.safe_load(open(RIG))
    fn(data)
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("fn, camera, key, words", [
    (lambda d: d["cameras"]["fixed"]["T_world_cam"][0].__setitem__(0, 2.0), "fixed", "T_world_cam", "orthonormal"),
    (lambda d: d["cameras"]["wrist"]["K"][1].__setitem__(1, 0.0), "wrist", "K", "positive"),
    (lambda d: d["cameras"]["wrist"].__setitem__("width", 0), "wrist", "width", "positive integer"),
    (lambda d: d["cameras"]["wrist"]["dist"].__setitem__(0, float("nan")), "wrist", "dist", "NaN"),
    (lambda d: d["cameras"]["wrist"].__setitem__("mount", "panda_link99"), "wrist", "mount", "not in the robot"),
    (lambda d: d["cameras"]["wrist"].pop("mount"), "wrist", "mount", "needs a link name"),
    (lambda d: d["cameras"]["fixed"].__setitem__("dist", [0.1, 0.2]), "fixed", "dist", "takes 4 or 5"),
    (lambda d: d["cameras"]["fixed"].__setitem__("mount", "panda_hand"), "fixed", None, "has both T_world_cam"),
])
def test_errors_name_file_camera_and_key(tmp_path, fn, camera, key, words):
    path = mutate(tmp_path / "bad.yaml", fn)
    with pytest.raises(InputError) as err:
        load_rig(path)
    msg = str(err.value)
    assert "bad.yaml" in msg and f"camera '{camera}'" in msg and words in msg and "\n" not in msg
    if key:
        assert f"key '{key}'" in msg


def test_file_level_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_rig(tmp_path / "nope.yaml")
    (tmp_path / "a.yaml").write_text("cameras: [unclosed")
    with pytest.raises(InputError, match="invalid YAML at line"):
        load_rig(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("cameras: {}\n")
    with pytest.raises(InputError, match="version"):
        load_rig(tmp_path / "b.yaml")


def test_intrinsics_only_camera_round_trips_and_refuses_pose(tmp_path):
    data = yaml.safe_load(open(RIG))
    del data["cameras"]["fixed"]["T_world_cam"]
    rig = rig_from_dict(data, source="x.yaml")
    assert not rig.cameras["fixed"].has_pose
    save_rig(rig, tmp_path / "r.yaml")
    assert "T_world_cam" not in yaml.safe_load(open(tmp_path / "r.yaml"))["cameras"]["fixed"]
    with pytest.raises(InputError, match="no pose yet"):
        rig.T_world_cam("fixed")


def test_session_rig_cameras_without_poses_load(tmp_path):
    """A calibration session's rig: a wrist camera with its mount but no T_link_cam yet, a fixed
    camera without T_world_cam; both load, round-trip, and say what they lack when a pose is asked."""
    def strip(d):
        d["cameras"]["wrist"].pop("T_link_cam")
        d["cameras"]["fixed"].pop("T_world_cam")
    rig = load_rig(mutate(tmp_path / "session_rig.yaml", strip))
    wrist, fixed = rig.cameras["wrist"], rig.cameras["fixed"]
    assert wrist.mount == "panda_hand" and wrist.T_link_cam is None
    assert not wrist.has_pose and not wrist.is_mounted and not fixed.has_pose
    assert rig.joint_names("wrist") == [f"panda_joint{i}" for i in range(1, 8)]
    with pytest.raises(InputError, match="mounted on panda_hand but has no T_link_cam yet"):
        rig.T_world_cam("wrist", np.zeros(7))
    with pytest.raises(InputError, match="no pose yet"):
        rig.T_world_cam("fixed")
    save_rig(rig, tmp_path / "again.yaml")
    again = load_rig(tmp_path / "again.yaml")
    assert again.cameras["wrist"].mount == "panda_hand" and again.cameras["wrist"].T_link_cam is None
    placed = again.with_camera(again.cameras["wrist"].with_pose(np.eye(4)))
    assert placed.cameras["wrist"].is_mounted and np.allclose(placed.T_world_cam("wrist", np.zeros(7)),
                                                              rig.robot().fk(np.zeros(7), "panda_hand"))


def test_joint_offsets_round_trip_and_every_fk_of_the_rig_adds_them(tmp_path):
    """``robot.joint_offsets_rad`` (what ``calib handeye`` writes when it finds the arm's joints offset): kept
    exactly, and the rig's FK (cameras' poses, the robot it hands out) is the nominal FK at the offset joints."""
    from dataclasses import replace

    from rigtools.robot import load_robot

    offsets = {"panda_joint2": 0.003, "panda_joint5": -0.0045}
    rig = replace(load_rig(RIG), joint_offsets_rad=offsets)
    save_rig(rig, tmp_path / "rig.yaml")
    assert yaml.safe_load((tmp_path / "rig.yaml").read_text())["robot"]["joint_offsets_rad"] == offsets
    back = load_rig(tmp_path / "rig.yaml")
    assert back.joint_offsets_rad == offsets and dump_rig(back) == dump_rig(rig)
    q = np.random.default_rng(0).uniform(-1, 1, (3, 7))
    shifted = q + np.array([0, 0.003, 0, 0, -0.0045, 0, 0])
    nominal = load_robot("builtin:franka_panda")
    assert np.allclose(back.robot().fk(q, "panda_link8"), nominal.fk(shifted, "panda_link8"), atol=1e-15)
    assert np.allclose(back.robot().body_jacobian(q, "panda_link8"), nominal.body_jacobian(shifted, "panda_link8"))
    wrist = back.cameras["wrist"]
    assert np.allclose(back.T_world_cam("wrist", q[0]),
                       nominal.fk(shifted[0], wrist.mount) @ wrist.T_link_cam, atol=1e-15)
    assert back.robot().joint_names("panda_link8") == nominal.joint_names("panda_link8")
    # a rig without offsets hands out the nominal robot itself
    assert load_rig(RIG).robot() is nominal and load_rig(RIG).joint_offsets_rad is None


def test_origin_offsets_round_trip_and_every_fk_of_the_rig_moves_them(tmp_path):
    """``robot.origin_offsets_m`` (the joint origins' errors a hand-eye calibration with the link origins freed
    found): kept exactly, with joint offsets beside them, and the rig's FK is the arm with the origins moved
    at the offset joints (``Robot.fk_with_origin_offsets``; its reference FK the same)."""
    from dataclasses import replace

    from rigtools.robot import load_robot

    origins = {"panda_joint4": (0.0003, -0.0002, 0.0001), "panda_joint6": (0.0, 0.0004, -0.0003)}
    rig = replace(load_rig(RIG), joint_offsets_rad={"panda_joint2": 0.003}, origin_offsets_m=origins)
    save_rig(rig, tmp_path / "rig.yaml")
    assert yaml.safe_load((tmp_path / "rig.yaml").read_text())["robot"]["origin_offsets_m"] == {
        k: list(v) for k, v in origins.items()}
    back = load_rig(tmp_path / "rig.yaml")
    assert back.origin_offsets_m == origins and dump_rig(back) == dump_rig(rig)
    nominal = load_robot("builtin:franka_panda")
    chain = nominal.chain("panda_link8")
    O = np.array([origins.get(j.name, (0.0, 0.0, 0.0)) for j in chain])
    q = np.random.default_rng(1).uniform(-1, 1, (3, 7))
    shifted = q + np.array([0, 0.003, 0, 0, 0, 0, 0])
    want = nominal.fk_with_origin_offsets(shifted, "panda_link8", O)
    assert np.allclose(back.robot().fk(q, "panda_link8"), want, atol=1e-15)
    assert np.allclose(back.robot().fk_reference(q[0], "panda_link8"), want[0], atol=1e-15)
    assert np.abs(want - nominal.fk(shifted, "panda_link8"))[:, :3, 3].max() > 2e-4     # the origins do move it
    # to first order the move is the origin Jacobian's
    from rigtools.se3 import se3_exp
    J = nominal.origin_jacobian(shifted, "panda_link8")
    d = np.concatenate([origins.get(n, (0.0, 0.0, 0.0)) for n in nominal.joint_names("panda_link8")])
    lin = nominal.fk(shifted, "panda_link8") @ se3_exp(J @ d)
    assert np.abs(lin - want)[:, :3, 3].max() < 1e-8


@pytest.mark.parametrize("key, value, words", [
    ("joint_offsets_rad", {"panda_joint9": 0.01}, "not joints of"),
    ("joint_offsets_rad", {"panda_joint2": "x"}, "finite numbers"),
    ("joint_offsets_rad", {"panda_joint2": float("nan")}, "finite numbers"),
    ("joint_offsets_rad", [0.1, 0.2], "finite numbers"),
    ("origin_offsets_m", {"panda_joint9": [0, 0, 0]}, "not joints of"),
    ("origin_offsets_m", {"panda_joint2": [0.1, 0.2]}, "[x, y, z]"),
    ("origin_offsets_m", {"panda_joint2": 0.1}, "[x, y, z]"),
    ("origin_offsets_m", {"panda_joint2": [0, float("inf"), 0]}, "[x, y, z]")])
def test_bad_joint_or_origin_offsets_name_the_key(tmp_path, key, value, words):
    path = mutate(tmp_path / "bad.yaml", lambda d: d.setdefault("robot", {"urdf": "builtin:franka_panda"})
                  .__setitem__(key, value))
    with pytest.raises(InputError) as err:
        load_rig(path)
    msg = str(err.value)
    assert "bad.yaml" in msg and f"robot.{key}" in msg and words in msg and "\n" not in msg


def test_a_rig_with_origin_offsets_draws_its_chain_from_the_base(tmp_path):
    """``rig show``'s chain starts at the base link, which no joint moves: the moved origins' FK takes
    (B, 0) joint arrays (a reshape of an empty batch failed there)."""
    from dataclasses import replace

    from rigtools.draw import chain_points

    rig = replace(load_rig(RIG), origin_offsets_m={"panda_joint2": (0.001, 0.0, 0.0)})
    robot = rig.robot()
    pts = chain_points(robot, np.zeros((3, 7)), end_link="panda_link8")
    assert np.isfinite(pts).all()
    assert robot.fk(np.zeros((3, 0)), robot.base_link).shape == (3, 4, 4)
    assert robot.fk(np.zeros(0), robot.base_link).shape == (4, 4)
    assert robot.nominal.fk(np.zeros(7), "panda_link8").shape == (4, 4)


def _rays(rig, out, capsys):
    from clitools import run_cli
    return run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--out", out], capsys)


def test_a_K_for_another_resolution_is_refused_by_rig_rays(tmp_path, capsys):
    """A 1280x720 K in a 640x360 camera: exit 2 and one line naming file, camera and key, with the
    resolution the K fits; no rays."""
    from clitools import assert_one_line_error

    def shrink(d):
        d["cameras"]["fixed"].update(width=640, height=360, K=[[900.0, 0, 640.0], [0, 900.0, 360.0], [0, 0, 1]])
    rig = mutate(tmp_path / "rig.yaml", shrink)
    rc, _, err = _rays(rig, tmp_path / "rays.npy", capsys)
    line = assert_one_line_error(rc, err, rig, "camera 'fixed'", "key 'K'")
    assert line.endswith("principal point (640.0, 360.0) lies outside the 640x360 image: "
                         "a K for another resolution (1280x720?)"), line
    assert not (tmp_path / "rays.npy").exists()


def test_an_off_centre_principal_point_inside_the_image_is_accepted(tmp_path, capsys):
    def off_centre(d):
        d["cameras"]["fixed"]["K"] = [[615.0, 0, 610.0], [0, 615.0, 12.0], [0, 0, 1]]
    rig = mutate(tmp_path / "rig.yaml", off_centre)
    rc, _, err = _rays(rig, tmp_path / "rays.npy", capsys)
    assert rc == 0, err
    assert load_rig(rig).cameras["fixed"].camera.cx == 610.0 and (tmp_path / "rays.npy").is_file()
