import numpy as np
import pytest

from rigtools.perturb import Perturbation, perturb_rig, sample_camera_from_covariance
from rigtools.rig import load_rig
from rigtools.se3 import rotation_angle

RIG = "examples/franka_rig.yaml"


@pytest.fixture(scope="module")
def rig():
    return load_rig(RIG)


@pytest.mark.parametrize("p", [Perturbation(rot_deg=0.5), Perturbation(rot_deg=2.0, trans_mm=5.0),
                               Perturbation(focal_pct=1.5, principal_px=3.0),
                               Perturbation(rot_deg=1.0, trans_mm=10.0, focal_pct=2.0, principal_px=4.0)])
def test_exact_magnitudes_over_many_seeds(rig, p):
    for seed in range(60):
        new = perturb_rig(rig, seed=seed, perturbation=p)
        for name, rc in rig.cameras.items():
            nc = new.cameras[name]
            T0, T1 = rc.T_parent_cam, nc.T_parent_cam
            assert np.isclose(np.rad2deg(rotation_angle(T0[:3, :3].T @ T1[:3, :3])), p.rot_deg, atol=1e-9)
            # rotation is about the camera centre: the centre moves only by the translation
            assert np.isclose(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) * 1e3, p.trans_mm, atol=1e-9)
            sx, sy = nc.camera.fx / rc.camera.fx, nc.camera.fy / rc.camera.fy
            assert np.isclose(sx, sy) and np.isclose(abs(sx - 1) * 100, p.focal_pct, atol=1e-9)
            shift = np.hypot(nc.camera.cx - rc.camera.cx, nc.camera.cy - rc.camera.cy)
            assert np.isclose(shift, p.principal_px, atol=1e-9)
            assert np.array_equal(nc.camera.dist, rc.camera.dist)
            assert nc.is_mounted == rc.is_mounted and nc.mount == rc.mount


def test_directions_are_random_and_signs_both_occur(rig):
    axes, signs = [], set()
    for seed in range(200):
        rc = perturb_rig(rig, seed=seed, perturbation=Perturbation(rot_deg=1.0, focal_pct=1.0)).cameras["fixed"]
        axes.append(rc.calibration["perturbation"]["rot_axis"])
        signs.add(np.sign(rc.calibration["perturbation"]["focal_scale"] - 1))
    axes = np.array(axes)
    assert signs == {-1.0, 1.0}
    assert np.abs(axes.mean(0)).max() < 0.15          # roughly isotropic
    assert np.allclose(np.abs(axes).mean(0), 0.5, atol=0.08)  # E|x| = 1/2 on the unit sphere


def test_same_seed_same_output_and_direction_shared_across_magnitudes(rig):
    a = perturb_rig(rig, seed=7, perturbation=Perturbation(rot_deg=1.0, trans_mm=2.0))
    b = perturb_rig(rig, seed=7, perturbation=Perturbation(rot_deg=1.0, trans_mm=2.0))
    c = perturb_rig(rig, seed=7, perturbation=Perturbation(rot_deg=3.0, trans_mm=6.0))
    for name in rig.cameras:
        assert np.array_equal(a.cameras[name].T_parent_cam, b.cameras[name].T_parent_cam)
        pa, pc = a.cameras[name].calibration["perturbation"], c.cameras[name].calibration["perturbation"]
        assert np.allclose(pa["rot_axis"], pc["rot_axis"])
        assert np.allclose(np.array(pa["trans_parent_m"]) * 3, pc["trans_parent_m"])


def test_one_camera_only_and_same_draw_as_all(rig):
    one = perturb_rig(rig, seed=3, perturbation=Perturbation(rot_deg=1.0), cameras=["wrist"])
    both = perturb_rig(rig, seed=3, perturbation=Perturbation(rot_deg=1.0))
    assert np.array_equal(one.cameras["fixed"].T_world_cam, rig.cameras["fixed"].T_world_cam)
    assert np.array_equal(one.cameras["wrist"].T_link_cam, both.cameras["wrist"].T_link_cam)
    assert "perturbation" not in rig.cameras["wrist"].calibration  # input never modified


def test_gaussian_mode_statistics(rig):
    p = Perturbation(rot_deg=1.0, trans_mm=2.0, focal_pct=1.0, principal_px=2.0, mode="gaussian")
    rot, trans, focal = [], [], []
    for seed in range(400):
        rc = perturb_rig(rig, seed=seed, perturbation=p).cameras["fixed"]
        rec = rc.calibration["perturbation"]
        rot.append(rec["rot_deg"]), trans.append(rec["trans_mm"]), focal.append(rec["focal_scale"])
    # |N(0, s^2 I3)| is chi-3 distributed: E = s * 2 sqrt(2/pi)
    assert np.isclose(np.mean(rot), 1.0 * 2 * np.sqrt(2 / np.pi), rtol=0.08)
    assert np.isclose(np.mean(trans), 2.0 * 2 * np.sqrt(2 / np.pi), rtol=0.08)
    assert np.isclose(np.std(focal), 0.01, rtol=0.12)


def test_covariance_sampling_monte_carlo(rig):
    """Samples drawn from calibration.covariance have that covariance (Monte Carlo)."""
    names = ["rx", "ry", "rz", "tx", "ty", "tz", "fx", "cx"]
    A = np.random.default_rng(0).normal(size=(8, 8)) * 1e-3
    M = A @ A.T
    M[6, 6] += 4.0  # fx std ~2 px
    rc = rig.cameras["fixed"]
    rc = type(rc)(**{**rc.__dict__, "calibration": {"covariance": {"names": names, "matrix": M.tolist()}}})
    from rigtools.se3 import invert, rotvec_from_matrix
    deltas = []
    for seed in range(3000):
        s = sample_camera_from_covariance(rc, np.random.default_rng(seed))
        D = invert(rc.T_world_cam) @ s.T_world_cam
        xi_rot = rotvec_from_matrix(D[:3, :3])
        deltas.append(np.r_[xi_rot, s.calibration["perturbation"]["delta"]["tx"],
                            s.calibration["perturbation"]["delta"]["ty"], s.calibration["perturbation"]["delta"]["tz"],
                            s.camera.fx - rc.camera.fx, s.camera.cx - rc.camera.cx])
    C = np.cov(np.array(deltas).T)
    sd = np.sqrt(np.diag(M))
    assert np.allclose(np.sqrt(np.diag(C)), sd, rtol=0.08)
    corr_err = np.abs(C / np.outer(sd, sd) - M / np.outer(sd, sd)).max()
    assert corr_err < 0.1


@pytest.mark.parametrize("cov, words", [
    ({"names": ["rx", "ry"], "matrix": [[1, 0], [0, -1]]}, "positive semi-definite"),
    ({"names": ["rx", "ry"], "matrix": [[1, 0.5], [0, 1]]}, "symmetric"),
    ({"names": ["rx", "foo"], "matrix": [[1, 0], [0, 1]]}, "unknown parameter"),
    ({"names": ["rx"], "matrix": [[1, 0], [0, 1]]}, "1x1"),
])
def test_bad_covariance_is_refused(rig, cov, words):
    rc = rig.cameras["fixed"]
    rc = type(rc)(**{**rc.__dict__, "calibration": {"covariance": cov}})
    with pytest.raises(ValueError, match=words):
        sample_camera_from_covariance(rc, np.random.default_rng(0))


def test_a_sample_beyond_the_image_is_kept_in_memory_and_refused_when_written(rig, tmp_path, capsys):
    """A perturbation that puts the principal point outside the image is a usable camera in memory (the
    sweep's, at its largest magnitudes on small images) but a rig no reader takes back: rig perturb
    refuses to write it, naming the camera and the flag."""
    import yaml
    from clitools import assert_one_line_error, run_cli

    rc = rig.cameras["fixed"]
    rc = type(rc)(**{**rc.__dict__, "calibration": {"covariance": {"names": ["cx", "cy"],
                                                                   "matrix": [[4.0, 0.0], [0.0, 4.0]]}}})
    far = sample_camera_from_covariance(rc, np.random.default_rng(0), scale=1e4)    # in memory: kept
    assert far.camera.principal_point_problem() is not None
    path = tmp_path / "rig.yaml"
    data = yaml.safe_load(open(RIG).read())
    data["cameras"]["fixed"]["calibration"] = {"covariance": {"names": ["cx", "cy"], "matrix": [[4.0, 0.0], [0.0, 4.0]]}}
    path.write_text(yaml.safe_dump(data))
    for flags, words in ((["--from-covariance", "--scale", "10000"], "--scale 10000's sample moves the principal point"),
                         (["--principal-px", "5000"], "--principal-px 5000 moves the principal point")):
        out = tmp_path / "out.yaml"
        code, _, err = run_cli(["rig", "perturb", "--rig", path, "--camera", "fixed", *flags, "--out", out], capsys)
        assert_one_line_error(code, err, "rig.yaml", "camera 'fixed'", words, "no command reads back")
        assert not out.exists()


def test_no_covariance_is_refused(rig):
    with pytest.raises(ValueError, match="no calibration.covariance"):
        perturb_rig(rig, seed=0, from_covariance=True)


@pytest.mark.parametrize("kwargs", [dict(rot_deg=-1), dict(trans_mm=np.nan), dict(focal_pct=100), dict(mode="uniform")])
def test_bad_perturbation_values(kwargs):
    with pytest.raises(ValueError):
        Perturbation(**kwargs)


def test_an_exact_rotation_beyond_180_deg_is_refused():
    """400 deg would be written as a 40 deg rotation while the record says 400: refused; gaussian stds are not angles."""
    with pytest.raises(ValueError, match="at most 180"):
        Perturbation(rot_deg=400.0)
    assert Perturbation(rot_deg=180.0).rot_deg == 180.0 and Perturbation(rot_deg=400.0, mode="gaussian").rot_deg == 400
