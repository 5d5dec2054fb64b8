import numpy as np
import pytest

from rigtools.errors import InputError
from rigtools.logs import read_joint_table
from rigtools.robot import Robot, franka_fk_dh, load_robot, resolve_urdf

ARM = [f"panda_joint{i}" for i in range(1, 8)]


@pytest.fixture(scope="module")
def panda():
    return load_robot("builtin:franka_panda")


def random_q(robot, n, seed=0):
    lim = robot.joint_limits("panda_link8")
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 7))


def test_builtin_panda_structure(panda):
    assert panda.base_link == "panda_link0"
    assert panda.joint_names("panda_link8") == ARM
    assert panda.joint_names("panda_hand") == ARM
    assert panda.joint_names("panda_link3") == ARM[:3]
    assert {"panda_hand", "panda_hand_tcp"} <= set(panda.links)


def test_fk_matches_dh_table(panda):
    q = random_q(panda, 200)
    T = panda.fk(q, "panda_link8")
    err = max(np.abs(T[i] - franka_fk_dh(q[i])).max() for i in range(len(q)))
    assert err < 1e-9


def test_batched_fk_matches_yourdfpy_float64(panda):
    q = random_q(panda, 50, seed=1)
    for link in ("panda_link8", "panda_hand_tcp", "panda_link4"):
        n = len(panda.joint_names(link))
        T = panda.fk(q[:, :n], link)
        ref = np.stack([panda.fk_reference(qi[:n], link) for qi in q])
        assert T.dtype == np.float64
        # pytorch-kinematics alone would be ~1e-7 off (float32 origins); the patched chain is exact
        assert np.abs(T - ref).max() < 1e-12


def test_fk_hand_and_shapes(panda):
    q = random_q(panda, 6).reshape(2, 3, 7)
    T8, Th = panda.fk(q, "panda_link8"), panda.fk(q, "panda_hand")
    assert Th.shape == (2, 3, 4, 4)
    Rz = np.array([[np.cos(-np.pi / 4), -np.sin(-np.pi / 4), 0], [np.sin(-np.pi / 4), np.cos(-np.pi / 4), 0], [0, 0, 1]])
    assert np.allclose(Th[..., :3, :3], T8[..., :3, :3] @ Rz, atol=1e-14)
    assert np.allclose(Th[..., :3, 3], T8[..., :3, 3], atol=1e-14)
    with pytest.raises(ValueError, match="7 joint values"):
        panda.fk(np.zeros(6), "panda_link8")


def test_fk_at_zero_config_known_values(panda):
    # at q = 0 the flange sits at x = a4 - a5... (0.088 m) and z = 0.333 + 0.316 + 0.384 - 0.107
    T = panda.fk(np.zeros(7), "panda_link8")
    assert np.allclose(T[:3, 3], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-15)
    assert np.allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-15)


def test_user_urdf_with_extra_branch(tmp_path):
    text = resolve_urdf("builtin:franka_panda").read_text().replace("</robot>", """
  <link name="panda_leftfinger"/>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/><child link="panda_leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
</robot>""")
    path = tmp_path / "panda_fingers.urdf"
    path.write_text(text)
    robot = Robot(path)
    assert robot.joint_names("panda_hand") == ARM  # the finger does not move the hand
    q = np.r_[random_q(robot, 1)[0], 0.03]
    T = robot.fk(q, "panda_leftfinger")
    assert np.abs(T - robot.fk_reference(q, "panda_leftfinger")).max() < 1e-12


def test_bad_urdf_is_input_error(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j'")
    with pytest.raises(InputError, match="bad.urdf"):
        Robot(bad)
    with pytest.raises(InputError, match="not found"):
        Robot(tmp_path / "missing.urdf")


def write_log(path, rows, header="t," + ",".join(ARM)):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def test_joint_log_reads_extra_columns_and_order(tmp_path, panda):
    q = np.array([0.1, -0.5, 0.2, -2.0, 0.3, 1.5, 0.7])
    header = "gripper,t," + ",".join(reversed(ARM))
    rows = [",".join(["0.04", f"{t}"] + [str(v) for v in reversed(q + t)]) for t in (0.0, 0.1, 0.25)]
    table = read_joint_table(write_log(tmp_path / "log.csv", rows, header), joint_names=ARM,
                             limits=panda.joint_limits("panda_link8"))
    assert np.allclose(table.t_s, [0.0, 0.1, 0.25])
    assert np.allclose(table.q[2], q + 0.25)


@pytest.mark.parametrize("rows, header, words", [
    (["0.0,1,2,3,4,5,6"], "t," + ",".join(ARM[:6]), "missing column panda_joint7"),
    (["0.0,0,0,0,-1,0,1"], None, "line 2: 7 fields"),
    (["0.0,0,0,0,-1,0,1,0", "0.0,0,0,0,-1,0,1,0"], None, "line 3, column t: time 0 s does not increase"),
    (["0.0,0,nan,0,-1,0,1,0"], None, "column panda_joint2: value is nan"),
    (["0.0,0,abc,0,-1,0,1,0"], None, "'abc' is not a number"),
    (["0.0,0,0,0,-90,0,90,0"], None, "outside the joint limits"),
    ([], None, "no rows"),
])
def test_joint_log_errors(tmp_path, panda, rows, header, words):
    path = write_log(tmp_path / "log.csv", rows, header or "t," + ",".join(ARM))
    with pytest.raises(InputError, match=words) as err:
        read_joint_table(path, joint_names=ARM, limits=panda.joint_limits("panda_link8"))
    assert "log.csv" in str(err.value) and "\n" not in str(err.value)


def test_body_jacobian_is_the_derivative_of_fk_in_the_link_frame(panda):
    """``fk(q + dq) ~= fk(q) @ se3_exp(J dq)`` to second order: per joint, the difference shrinks as h^2."""
    from rigtools.se3 import se3_exp

    q = random_q(panda, 5, seed=2)
    for link in ("panda_link8", "panda_hand_tcp", "panda_link4"):
        n = len(panda.joint_names(link))
        J = panda.body_jacobian(q[:, :n], link)
        assert J.shape == (5, 6, n) and J.dtype == np.float64
        for j in range(n):
            err = []
            for h in (1e-3, 1e-4):
                dq = np.zeros(n)
                dq[j] = h
                err.append(np.abs(panda.fk(q[:, :n] + dq, link)
                                  - panda.fk(q[:, :n], link) @ se3_exp(h * J[:, :, j])).max())
            # second order: 100x smaller for 10x smaller h (unless exact already: a joint whose motion is linear)
            assert err[1] < 2e-8 and (err[1] < err[0] / 50 or err[0] < 1e-10)
    # float64 throughout: central differences of the float64 FK agree to 1e-9 (pytorch-kinematics' own
    # Jacobian, on its float32-parsed frames, was 8.6e-8 off)
    from rigtools.se3 import invert, rotvec_from_matrix
    J = panda.body_jacobian(q, "panda_link8")
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        D = invert(panda.fk(q - dq, "panda_link8")) @ panda.fk(q + dq, "panda_link8")
        w = rotvec_from_matrix(D[:, :3, :3])
        v = D[:, :3, 3] - 0.5 * np.cross(w, D[:, :3, 3])          # se3_exp's inverse to second order
        num = np.concatenate([w, v], axis=1) / (2 * h)
        assert np.abs(num - J[:, :, j]).max() < 1e-9
    # the last joint of the Panda turns the flange about its own z axis: (0, 0, 1, 0, 0, 0) at every q
    assert np.allclose(panda.body_jacobian(q, "panda_link8")[:, :, 6], [0, 0, 1, 0, 0, 0], atol=1e-12)
    assert panda.body_jacobian(q.reshape(5, 1, 7), "panda_link8").shape == (5, 1, 6, 7)
    with pytest.raises(ValueError, match="7 joint values"):
        panda.body_jacobian(np.zeros(6), "panda_link8")


def test_origin_jacobian_is_what_moving_a_joint_origin_does():
    """Each movable joint's origin moved by 1e-6 m along x, y, z (``calib.synthetic.fk_with_errors``): the
    link's body twist is the Jacobian's column, no rotation, to the finite difference's precision."""
    from calib.synthetic import fk_with_errors
    from rigtools.se3 import invert, rotvec_from_matrix

    robot = load_robot("builtin:franka_panda")
    q = np.array([[0.1, -0.4, 0.2, -2.0, 0.3, 1.8, 0.7], [-0.5, 0.3, -0.1, -1.5, -0.4, 2.2, -0.3]])
    J = robot.origin_jacobian(q, "panda_link8")
    assert J.shape == (2, 6, 21)
    chain = robot.chain("panda_link8")
    movable = [j for j, joint in enumerate(chain) if joint.movable]
    L0 = robot.fk(q, "panda_link8")
    for col, (j, c) in enumerate((j, c) for j in movable for c in range(3)):
        o = np.zeros((len(chain), 3))
        o[j, c] = 1e-6
        L1 = fk_with_errors(robot, q, "panda_link8", origin_offsets_m=o)
        for b in range(2):
            D = invert(L0[b]) @ L1[b]                                  # small: its log is (rotvec, translation)
            np.testing.assert_allclose(np.r_[rotvec_from_matrix(D[:3, :3]), D[:3, 3]] / 1e-6, J[b, :, col],
                                       atol=1e-6)


URDF_ONE_JOINT = """<?xml version="1.0"?>
<robot name="t">
  <link name="base"/><link name="l1"/>{extra}
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="{xyz}" rpy="0 0 0"/>
    <axis xyz="{axis}"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


@pytest.mark.parametrize("xyz, axis, extra, said", [
    ("0 0 0.1", "0 0 0", "", "joint 'j1' has a zero or non-finite axis"),
    ("0 0 0.1", "0 nan 1", "", "joint 'j1' has a zero or non-finite axis"),
    ("nan 0 0.1", "0 0 1", "", "joint 'j1' has a non-finite origin"),
    ("0 0 0.1", "0 0 1", '<link name="a"/><link name="b"/><joint name="ja" type="fixed"><parent link="a"/>'
     '<child link="b"/></joint><joint name="jb" type="fixed"><parent link="b"/><child link="a"/></joint>',
     "the joints form a loop through link"),
])
def test_a_urdf_that_would_give_nan_poses_or_never_return_is_refused(tmp_path, capfd, xyz, axis, extra, said):
    """A zero axis or a NaN origin gave all-NaN rays and poses with exit 0; a loop off the root made
    ``chain`` loop forever. Refused when the URDF is read, in one line, nothing else printed."""
    path = tmp_path / "r.urdf"
    path.write_text(URDF_ONE_JOINT.format(xyz=xyz, axis=axis, extra=extra))
    with pytest.raises(InputError, match=said):
        Robot(path)
    path.write_text(URDF_ONE_JOINT.format(xyz=xyz, axis=axis, extra=extra)[:60])
    with pytest.raises(InputError, match=r"malformed URDF \(not well-formed XML"):
        Robot(path)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
