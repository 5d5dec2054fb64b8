"""Pose-log readers (CONTRACT.md "Hand-eye poses" and the vendor layouts of --pose-format)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rigtools.errors import InputError
from rigtools.logs import read_pose_table
from rigtools.se3 import make_transform

RNG = np.random.default_rng(3)
POSES = [make_transform(Rotation.random(random_state=k).as_matrix(), RNG.uniform(-0.8, 0.8, 3)) for k in range(4)]
NAMES = [f"{k:04d}.png" for k in range(4)]


def write(tmp_path, name, header, rows):
    p = tmp_path / name
    p.write_text("\n".join([header] + [",".join([n] + [f"{v:.12g}" for v in r]) for n, r in zip(NAMES, rows)]) + "\n")
    return p


def check(table, tol=1e-9):
    assert table.images == NAMES
    np.testing.assert_allclose(table.T_world_link, np.stack(POSES), atol=tol)


def test_xyzq_either_quaternion_sign(tmp_path):
    rows = []
    for k, T in enumerate(POSES):
        q = Rotation.from_matrix(T[:3, :3]).as_quat() * (-1 if k % 2 else 1)
        rows.append(np.r_[T[:3, 3], q])
    check(read_pose_table(write(tmp_path, "p.csv", "image,x,y,z,qx,qy,qz,qw", rows)))
    rows_mm = [np.r_[r[:3] * 1e3, r[3:]] for r in rows]
    check(read_pose_table(write(tmp_path, "mm.csv", "image,x,y,z,qx,qy,qz,qw", rows_mm), units="mm,deg"))


def test_matrix_layouts_row_and_column_major(tmp_path):
    head = "image," + ",".join(f"m{k}" for k in range(16))
    check(read_pose_table(write(tmp_path, "rm.csv", head, [T.reshape(-1) for T in POSES]), fmt="matrix4x4"))
    # libfranka's O_T_EE: 16 doubles, column-major
    check(read_pose_table(write(tmp_path, "cm.csv", head, [T.T.reshape(-1) for T in POSES]), fmt="libfranka"))
    with pytest.raises(InputError, match=r"rm\.csv.*line 2.*bottom row.*--pose-format matrix4x4"):
        read_pose_table(tmp_path / "rm.csv", fmt="libfranka")


@pytest.mark.parametrize("order", ["xyz", "ZYX", "XYZ", "zyz"])
def test_xyz_euler_orders_and_units(tmp_path, order):
    rows = [np.r_[T[:3, 3] * 1e3, Rotation.from_matrix(T[:3, :3]).as_euler(order, degrees=True)] for T in POSES]
    table = read_pose_table(write(tmp_path, "e.csv", "image,x,y,z,a,b,c", rows), fmt="xyzeuler", euler=order,
                            units="mm,deg")
    check(table, tol=1e-8)


def test_xyz_rotvec_defaults_to_radians(tmp_path):
    rows = [np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_rotvec()] for T in POSES]
    check(read_pose_table(write(tmp_path, "ur.csv", "image,x,y,z,rx,ry,rz", rows), fmt="xyzrotvec"))


def test_tum_matched_to_image_timestamps(tmp_path):
    from rigtools.se3 import tum_row_from_transform
    t = 1305031102.0 + np.arange(4) * 0.5
    (tmp_path / "p.tum").write_text("# t x y z qx qy qz qw\n" + "\n".join(
        " ".join(f"{v:.9f}" for v in np.r_[ti, tum_row_from_transform(T)]) for ti, T in zip(t, POSES)) + "\n")
    images = [f"{ti + 0.004:.6f}.png" for ti in t]               # 4 ms after each pose sample
    table = read_pose_table(tmp_path / "p.tum", fmt="tum", images=images, max_dt_s=0.01)
    assert table.images == images and list(table.rows) == [2, 3, 4, 5]
    assert np.abs(table.T_world_link[:, :3, 3] - np.stack(POSES)[:, :3, 3]).max() < 0.02
    with pytest.raises(InputError, match=r"p\.tum.*no pose within 0\.001 s"):
        read_pose_table(tmp_path / "p.tum", fmt="tum", images=images, max_dt_s=0.001)
    with pytest.raises(InputError, match="named by its timestamp"):
        read_pose_table(tmp_path / "p.tum", fmt="tum", images=["shot1.png"])


def test_tum_positions_in_mm_are_refused_naming_the_units(tmp_path):
    """TUM is metres; a log in mm puts the link hundreds of metres out: refused, --units named."""
    from rigtools.se3 import tum_row_from_transform
    t = 100.0 + np.arange(4) * 0.5
    rows = [np.r_[ti, tum_row_from_transform(T)] for ti, T in zip(t, POSES)]
    for r in rows:
        r[1:4] *= 1e3
    (tmp_path / "mm.tum").write_text("\n".join(" ".join(f"{v:.9f}" for v in r) for r in rows) + "\n")
    images = [f"{ti:.6f}.png" for ti in t]
    with pytest.raises(InputError, match=r"mm\.tum: the pose at image 100\.000000\.png \(line 1\): the pose's position "
                                         r"is .* m from the world origin.*give --units mm,"):
        read_pose_table(tmp_path / "mm.tum", fmt="tum", images=images, max_dt_s=0.01)
    table = read_pose_table(tmp_path / "mm.tum", fmt="tum", images=images, max_dt_s=0.01, units="mm,rad")
    np.testing.assert_allclose(table.T_world_link[:, :3, 3], np.stack(POSES)[:, :3, 3], atol=1e-9)


def test_tum_time_offset_matches_images_in_the_robot_clock(tmp_path):
    """Camera clock 40 ms ahead of the robot's: image 't' gets the pose logged at 't - 0.04'; Unix
    times are differenced exactly (a 3 us gap survives, float64 of 1.3e9 s alone resolves 2.4e-7 s)."""
    from rigtools.se3 import tum_row_from_transform
    t_text = ["1305031102.000000", "1305031102.500000", "1305031103.000000", "1305031103.500000"]
    (tmp_path / "p.tum").write_text("\n".join(
        t + " " + " ".join(f"{v:.9f}" for v in tum_row_from_transform(T)) for t, T in zip(t_text, POSES)) + "\n")
    images = ["1305031102.540000.png", "1305031103.040003.png"]      # poses 1 and 2, 40 ms (+3 us) later
    table = read_pose_table(tmp_path / "p.tum", fmt="tum", images=images, max_dt_s=1e-5, time_offset_s=0.04)
    assert list(table.rows) == [2, 3]
    np.testing.assert_allclose(table.T_world_link[0], POSES[1], atol=1e-9)
    with pytest.raises(InputError, match=r"1305031102\.540000 s, 1305031102\.560000 s in the robot's clock"):
        read_pose_table(tmp_path / "p.tum", fmt="tum", images=images, max_dt_s=1e-5, time_offset_s=-0.02)
    with pytest.raises(InputError, match="no pose within"):
        read_pose_table(tmp_path / "p.tum", fmt="tum", images=images, max_dt_s=1e-5)


@pytest.mark.parametrize("header,row,message", [
    ("image,x,y,z,qx,qy,qz", "a.png,0,0,0,0,0,0", "missing column qw"),
    ("image,x,y,z,qx,qy,qz,qw", "a.png,0,0,zero,0,0,0,1", "line 2, column z: 'zero' is not a number"),
    ("image,x,y,z,qx,qy,qz,qw", "a.png,0,0,0,0,0,0,2", "line 2, columns qx,qy,qz,qw: quaternion norm is 2"),
    ("image,x,y,z,qx,qy,qz,qw", "a.png,0,0,0,0,0", "line 2: 6 fields"),
])
def test_bad_rows_name_file_line_and_column(tmp_path, header, row, message):
    p = tmp_path / "bad.csv"
    p.write_text(f"{header}\n{row}\n")
    with pytest.raises(InputError, match="bad.csv") as exc:
        read_pose_table(p)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_options(tmp_path):
    p = write(tmp_path, "e.csv", "image,x,y,z,a,b,c", [np.zeros(6)] * 4)
    with pytest.raises(InputError, match="--euler"):
        read_pose_table(p, fmt="xyzeuler", euler="xxy", units="m,deg")
    with pytest.raises(InputError, match="--units"):
        read_pose_table(p, fmt="xyzeuler", units="inch,deg")
    with pytest.raises(InputError, match="image plus 16 numbers"):
        read_pose_table(p, fmt="matrix4x4")


def test_rig_with_a_robot_known_only_by_logged_links(tmp_path):
    """A hand-eye calibration from a pose log of a robot without a URDF: the rig records the link."""
    from rigtools.camera import Camera
    from rigtools.rig import Rig, RigCamera, load_rig, save_rig

    cam = Camera(640, 480, "pinhole", [[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    rig = Rig({"wrist": RigCamera("wrist", cam, mount="flange", T_link_cam=POSES[0])}, links=("flange",))
    save_rig(rig, tmp_path / "r.yaml")
    back = load_rig(tmp_path / "r.yaml")
    assert back.links == ("flange",) and back.cameras["wrist"].mount == "flange"
    with pytest.raises(InputError, match="known only by its link names"):
        back.T_world_cam("wrist", np.zeros(7))
    text = (tmp_path / "r.yaml").read_text().replace("mount: flange", "mount: flang")
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(InputError, match=r"bad\.yaml.*'flang' is not among the robot's links \(flange\)"):
        load_rig(tmp_path / "bad.yaml")


def test_poses_from_values_is_the_row_parser_of_the_pose_logs():
    from rigtools.logs import poses_from_values

    xyzq = np.stack([np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat()] for T in POSES])
    np.testing.assert_allclose(poses_from_values(xyzq, fmt="xyzq"), np.stack(POSES), atol=1e-12)
    np.testing.assert_allclose(poses_from_values(np.stack([T.T.reshape(-1) for T in POSES]), fmt="libfranka"),
                               np.stack(POSES), atol=1e-12)
    bad = xyzq.copy()
    bad[2, 3:] = [0.5, 0.5, 0.5, 0.9]
    with pytest.raises(InputError, match="frame 12, columns qx,qy,qz,qw: quaternion norm"):
        poses_from_values(bad, fmt="xyzq", lines=np.arange(10, 14), row_word="frame")
    with pytest.raises(InputError, match="wants 7 numbers"):
        poses_from_values(xyzq[:, :6], fmt="xyzq")
    with pytest.raises(InputError, match="not a row layout"):
        poses_from_values(xyzq, fmt="tum")


# ---- units the numbers belie are asked for, never guessed ----------------------------------------

def test_xyzeuler_has_no_default_angle_unit(tmp_path):
    """Euler angles are logged in degrees and in radians alike: without --units the log is refused
    (a log in radians read as degrees was up to 177 deg off); given, either reads right."""
    from rigtools.logs import poses_from_values

    for degrees, units in ((True, "m,deg"), (False, "m,rad")):
        rows = [np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=degrees)] for T in POSES]
        p = write(tmp_path, f"e{units[-3:]}.csv", "image,x,y,z,a,b,c", rows)
        with pytest.raises(InputError, match=r"--pose-format xyzeuler needs --units m,deg or m,rad .*cannot be told"):
            read_pose_table(p, fmt="xyzeuler")
        check(read_pose_table(p, fmt="xyzeuler", units=units))
    with pytest.raises(InputError, match=r"^--state-format xyzeuler needs --units"):
        poses_from_values(np.zeros((1, 6)), fmt="xyzeuler", format_flag="--state-format")


@pytest.mark.parametrize("fmt", ["xyzq", "matrix4x4", "xyzeuler", "xyzrotvec"])
def test_positions_in_mm_read_as_metres_are_refused(tmp_path, fmt):
    """A pose farther from the world origin than any lab robot's world frame puts it (50 m) is in mm: asked for."""
    def row(T, scale):
        if fmt == "xyzq":
            return np.r_[T[:3, 3] * scale, Rotation.from_matrix(T[:3, :3]).as_quat()]
        if fmt == "matrix4x4":
            M = T.copy()
            M[:3, 3] *= scale
            return M.reshape(-1)
        rot = Rotation.from_matrix(T[:3, :3])
        return np.r_[T[:3, 3] * scale, rot.as_euler("xyz", degrees=True) if fmt == "xyzeuler" else rot.as_rotvec()]

    head = {"xyzq": "image,x,y,z,qx,qy,qz,qw", "matrix4x4": "image," + ",".join(f"m{k}" for k in range(16)),
            "xyzeuler": "image,x,y,z,a,b,c", "xyzrotvec": "image,x,y,z,rx,ry,rz"}[fmt]
    angle = {"xyzeuler": "deg", "xyzrotvec": "rad"}.get(fmt, "deg")
    p = write(tmp_path, "mm.csv", head, [row(T, 1e3) for T in POSES])
    d_m = np.linalg.norm(POSES[0][:3, 3]) * 1e3
    with pytest.raises(InputError) as exc:
        read_pose_table(p, fmt=fmt, units=f"m,{angle}")
    assert str(exc.value) == (f"{p}: line 2: the pose's position is {d_m:.1f} m from the world origin, more than "
                              f"50 m: are the positions in mm? give --units mm,{angle} (poses in a world frame that "
                              "far from the robot are not supported: give them in the robot base frame)")
    check(read_pose_table(p, fmt=fmt, units=f"mm,{angle}"), tol=1e-8)


@pytest.mark.parametrize("fmt", ["xyzeuler", "xyzrotvec"])
def test_degrees_read_as_radians_are_refused(tmp_path, fmt):
    """Angles in radians stay within a turn; degrees given as radians (xyzrotvec's default) exceed it."""
    rot = [Rotation.from_matrix(T[:3, :3]) for T in POSES]
    rows = [np.r_[T[:3, 3], r.as_euler("xyz", degrees=True) if fmt == "xyzeuler" else np.degrees(r.as_rotvec())]
            for T, r in zip(POSES, rot)]
    p = write(tmp_path, "deg.csv", "image,x,y,z,a,b,c", rows)
    with pytest.raises(InputError, match=r"deg\.csv: line 2: .* rad, more than a turn: are the angles in degrees\? "
                                         r"give --units m,deg"):
        read_pose_table(p, fmt=fmt, units="m,rad" if fmt == "xyzeuler" else None)
    check(read_pose_table(p, fmt=fmt, units="m,deg"))
