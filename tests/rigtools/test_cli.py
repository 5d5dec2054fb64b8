"""End-to-end tests of the implemented ``anyview rig`` commands (CONTRACT.md "Command line").

The commands run in-process through ``rigtools.cli.main``; one test runs the installed
``anyview`` console script to check exit status 2 and no traceback for real. Every bad input is
written into ``tmp_path`` by editing the example rig / joint log, and must give exit status 2,
exactly one line on stderr naming the offending file (and camera / key), and no output file
(nor a leftover temporary ``.NAME.*``) in the output folder.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rigtools.cli import main
from rigtools.rig import load_rig
from clitools import assert_one_line_error, run_cli  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_RIG = REPO / "examples" / "franka_rig.yaml"
EXAMPLE_LOG = REPO / "examples" / "joint_log.csv"
RIG_TEXT = EXAMPLE_RIG.read_text()
LOG_TEXT = EXAMPLE_LOG.read_text()
LOG_LINES = LOG_TEXT.splitlines()
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


# ---- helpers ---------------------------------------------------------------------------------

@pytest.fixture
def dirs(tmp_path):
    """(input folder, output folder): outputs go to their own folder so that it must stay empty."""
    d_in, d_out = tmp_path / "in", tmp_path / "out"
    d_in.mkdir()
    d_out.mkdir()
    return d_in, d_out


def assert_no_output(d_out: Path, out: Path | None = None):
    """Nothing in the output folder: no output file, no temporary ``.NAME.*``."""
    assert list(d_out.iterdir()) == [], f"output folder not empty: {sorted(p.name for p in d_out.iterdir())}"
    if out is not None:
        assert not out.exists()
        assert not list(out.parent.glob(f".{out.name}.*"))


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def edit_rig(old: str, new: str, *, count: int = 1) -> str:
    assert old in RIG_TEXT, f"example rig changed: {old!r} not found"
    return RIG_TEXT.replace(old, new, count)


def log_with(lines: list[str]) -> str:
    return "\n".join(lines) + "\n"


def log_set_cell(lineno: int, column: str, value: str) -> str:
    """The example log with the cell (1-based line, column name) replaced."""
    lines = list(LOG_LINES)
    header = lines[0].split(",")
    row = lines[lineno - 1].split(",")
    row[header.index(column)] = value
    lines[lineno - 1] = ",".join(row)
    return log_with(lines)


def quat_xyzw_to_matrix(q):
    """Independent quaternion (x, y, z, w) -> rotation matrix (Hamilton convention)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def example_log_arrays():
    header = LOG_LINES[0].split(",")
    rows = np.array([[float(v) for v in line.split(",")] for line in LOG_LINES[1:] if line.strip()])
    t = rows[:, header.index("t")]
    q = rows[:, [header.index(j) for j in JOINTS]]
    return t, q


def check_plucker(rays: np.ndarray, centre: np.ndarray):
    """d unit norm, m = c x d (so m . d = 0)."""
    d, m = rays[..., :3].astype(np.float64), rays[..., 3:].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(m, np.cross(np.broadcast_to(centre[..., None, :], d.shape), d), atol=1e-5)
    np.testing.assert_allclose(np.sum(m * d, axis=-1), 0.0, atol=1e-5)


# ---- happy paths -----------------------------------------------------------------------------

def test_wrist_poses_tum_matches_rig_fk(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    out = d_out / "wrist.tum"
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", log,
                          "--out", out], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in d_out.iterdir()) == ["wrist.tum"]  # no temporaries left
    assert rig.read_text() == RIG_TEXT and log.read_text() == LOG_TEXT  # inputs untouched

    t_log, q_log = example_log_arrays()
    lines = [ln for ln in out.read_text().splitlines() if ln.strip()]
    assert len(lines) == len(t_log)
    values = np.array([[float(v) for v in ln.split()] for ln in lines])
    assert values.shape == (len(t_log), 8)
    np.testing.assert_allclose(values[:, 0], t_log, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(values[:, 4:8], axis=1), 1.0, atol=1e-9)

    loaded = load_rig(rig)
    for (_, x, y, z, qx, qy, qz, qw), q in zip(values, q_log):
        T = loaded.T_world_cam("wrist", q)
        np.testing.assert_allclose([x, y, z], T[:3, 3], atol=1e-9)
        np.testing.assert_allclose(quat_xyzw_to_matrix([qx, qy, qz, qw]), T[:3, :3], atol=1e-9)


def test_rays_fixed_camera(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "rays.npy"
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--out", out], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in d_out.iterdir()) == ["rays.npy"]
    assert rig.read_bytes() == RIG_TEXT.encode()
    rays = np.load(out, allow_pickle=False)
    assert rays.dtype == np.float32
    assert rays.shape == (64, 6)
    T = load_rig(rig).T_world_cam("fixed")
    check_plucker(rays, T[:3, 3])
    # the centre token of an 8x8 grid looks roughly along the optical axis (z of the camera)
    d = rays[:, :3].astype(np.float64)
    assert np.max(d @ T[:3, 2]) > 0.99


def test_rays_mounted_camera_with_joints(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    out = d_out / "rays.npy"
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "wrist", "--joints", log,
                          "--image-size", 256, "--out", out], capsys)
    assert rc == 0, err
    assert sorted(p.name for p in d_out.iterdir()) == ["rays.npy"]
    assert rig.read_bytes() == RIG_TEXT.encode() and log.read_bytes() == LOG_TEXT.encode()
    rays = np.load(out, allow_pickle=False)
    t_log, q_log = example_log_arrays()
    assert rays.dtype == np.float32
    assert rays.shape == (len(t_log), 64, 6)
    T = load_rig(rig).T_world_cam("wrist", q_log)
    check_plucker(rays, T[:, :3, 3])


def test_rays_image_size_changes_token_count(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "rays.npy"
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--image-size", 128, "--out", out],
                         capsys)
    assert rc == 0, err
    assert np.load(out).shape == (16, 6)  # 4 x 4 tokens at stride 32


def test_rays_fixed_camera_with_joints(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    out = d_out / "rays.npy"
    try:
        rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--joints", log, "--out", out],
                             capsys)
    except Exception as exc:  # a traceback in the CLI is the bug
        pytest.fail(f"uncaught {type(exc).__name__}: {exc}")
    assert rc == 0, err
    rays = np.load(out)
    assert rays.shape == (len(example_log_arrays()[0]), 64, 6)
    single = load_rig(rig).T_world_cam("fixed")
    check_plucker(rays, np.broadcast_to(single[:3, 3], (rays.shape[0], 3)))


def test_perturb_valid_and_deterministic(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    opts = ["--rot-deg", 1, "--trans-mm", 5, "--focal-pct", 1, "--principal-px", 2]
    outs = {}
    for name, seed in (("a.yaml", 3), ("b.yaml", 3), ("c.yaml", 4)):
        rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", d_out / name, *opts, "--seed", seed], capsys)
        assert rc == 0, err
        outs[name] = (d_out / name).read_bytes()
    assert sorted(p.name for p in d_out.iterdir()) == ["a.yaml", "b.yaml", "c.yaml"]
    assert rig.read_bytes() == RIG_TEXT.encode()
    assert outs["a.yaml"] == outs["b.yaml"], "same seed must give byte-identical output"
    assert outs["a.yaml"] != outs["c.yaml"], "a different seed must give a different output"
    assert outs["a.yaml"] != RIG_TEXT.encode()

    original = load_rig(rig)
    for name in outs:
        new = load_rig(d_out / name)  # a valid rig file
        assert list(new.cameras) == list(original.cameras)
        for cam in ("fixed", "wrist"):
            old_c, new_c = original.cameras[cam], new.cameras[cam]
            assert new_c.is_mounted == old_c.is_mounted and new_c.mount == old_c.mount
            # exactly 1 degree about the camera centre, exactly 5 mm of the centre, focal by 1 %
            R = old_c.T_parent_cam[:3, :3].T @ new_c.T_parent_cam[:3, :3]
            angle = math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
            assert angle == pytest.approx(1.0, abs=1e-6)
            dc = np.linalg.norm(new_c.T_parent_cam[:3, 3] - old_c.T_parent_cam[:3, 3])
            assert dc == pytest.approx(0.005, abs=1e-9)
            sx, sy = new_c.camera.fx / old_c.camera.fx, new_c.camera.fy / old_c.camera.fy
            assert sx == pytest.approx(sy, abs=1e-12)
            assert min(abs(sx - 0.99), abs(sx - 1.01)) < 1e-12
            dpp = np.hypot(new_c.camera.cx - old_c.camera.cx, new_c.camera.cy - old_c.camera.cy)
            assert dpp == pytest.approx(2.0, abs=1e-9)


def test_perturb_single_camera_leaves_others(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "noisy.yaml"
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", out, "--camera", "wrist", "--rot-deg", 2], capsys)
    assert rc == 0, err
    original, new = load_rig(rig), load_rig(out)
    np.testing.assert_array_equal(new.cameras["fixed"].T_world_cam, original.cameras["fixed"].T_world_cam)
    assert not np.array_equal(new.cameras["wrist"].T_link_cam, original.cameras["wrist"].T_link_cam)


# ---- bad rig files ---------------------------------------------------------------------------

# (id, rig text or None for a missing file, strings the message must name besides the file)
BAD_RIGS = [
    ("missing", None, ["not found"]),
    ("invalid-yaml", edit_rig("robot: {urdf: 'builtin:franka_panda'}", "robot: {urdf: 'builtin:franka_panda'"),
     ["YAML"]),
    ("not-a-mapping", "- just\n- a list\n", []),
    ("version-missing", edit_rig("version: 1\n", ""), ["version"]),
    ("version-wrong", edit_rig("version: 1\n", "version: 2\n"), ["version"]),
    ("not-orthonormal", edit_rig("- [1.0, 0.0, 0.0, 0.0]", "- [1.0, 0.01, 0.0, 0.0]"),
     ["'fixed'", "T_world_cam", "orthonormal"]),
    ("reflection", edit_rig("- [1.0, 0.0, 0.0, 0.0]", "- [-1.0, 0.0, 0.0, 0.0]"),
     ["'fixed'", "T_world_cam", "reflection"]),
    ("bad-last-row", edit_rig("- [0.0, 0.0, 0.0, 1.0]", "- [0.0, 0.0, 0.1, 1.0]"), ["'fixed'", "T_world_cam"]),
    ("T_link_cam-not-orthonormal",
     edit_rig("- [0.0, 0.0, 1.0, 0.04]", "- [0.0, 0.0, 1.1, 0.04]"), ["'wrist'", "T_link_cam"]),
    ("T_link_cam-nan", edit_rig("- [0.0, 0.0, 1.0, 0.04]", "- [0.0, 0.0, 1.0, .nan]"), ["'wrist'", "T_link_cam"]),
    ("negative-focal", edit_rig("[615.0, 0.0, 321.5]", "[-615.0, 0.0, 321.5]"), ["'fixed'", "'K'"]),
    ("zero-focal", edit_rig("[0.0, 600.0, 242.0]", "[0.0, 0.0, 242.0]"), ["'wrist'", "'K'"]),
    ("width-zero", edit_rig("width: 640", "width: 0"), ["'fixed'", "width"]),
    ("height-zero", edit_rig("height: 480", "height: 0"), ["'fixed'", "height"]),
    ("nan-in-K", edit_rig("[615.0, 0.0, 321.5]", "[.nan, 0.0, 321.5]"), ["'fixed'", "'K'"]),
    ("nan-in-dist", edit_rig("dist: [-0.05, 0.08,", "dist: [-0.05, .nan,"), ["'fixed'", "dist"]),
    ("principal-point-outside", edit_rig("width: 640\n    height: 480", "width: 320\n    height: 240"),
     ["'fixed'", "'K'", "outside the 320x240 image", "640x480?"]),
    ("K-not-3x3", edit_rig("    - [0.0, 0.0, 1.0]\n", "", count=1), ["'fixed'", "'K'"]),
    ("dist-count", edit_rig("dist: [-0.05, 0.08, 0.0004, -0.0003, 0.0]", "dist: [-0.05, 0.08, 0.0004]"),
     ["'fixed'", "dist", "3"]),
    ("unknown-model", edit_rig("model: opencv", "model: kannala"), ["'fixed'", "model"]),
    ("mount-link-unknown", edit_rig("mount: panda_hand", "mount: panda_link99"), ["'wrist'", "mount", "panda_link99"]),
    ("both-poses", edit_rig("    mount: panda_hand\n", "    mount: panda_hand\n    T_world_cam: [[1, 0, 0, 0], "
                            "[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"), ["'wrist'"]),
]

COMMANDS = {
    "wrist-poses": lambda rig, log, out: ["rig", "wrist-poses", "--rig", rig, "--camera", "wrist",
                                          "--joints", log, "--out", out / "wrist.tum"],
    "rays": lambda rig, log, out: ["rig", "rays", "--rig", rig, "--camera", "fixed", "--out", out / "rays.npy"],
    "perturb": lambda rig, log, out: ["rig", "perturb", "--rig", rig, "--out", out / "noisy.yaml", "--rot-deg", 1],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("case, text, names", BAD_RIGS, ids=[c[0] for c in BAD_RIGS])
def test_bad_rig_file(case, text, names, command, dirs, capsys):
    d_in, d_out = dirs
    rig = d_in / "rig.yaml"
    if text is not None:
        write(rig, text)
    log = write(d_in / "log.csv", LOG_TEXT)
    rc, out, err = run_cli(COMMANDS[command](rig, log, d_out), capsys)
    assert_one_line_error(rc, err, rig, *names)
    assert_no_output(d_out)
    if text is not None:
        assert rig.read_text() == text
    assert log.read_text() == LOG_TEXT


def test_missing_urdf_names_the_urdf(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", edit_rig("'builtin:franka_panda'", "missing.urdf"))
    rc, _, err = run_cli(COMMANDS["wrist-poses"](rig, write(d_in / "log.csv", LOG_TEXT), d_out), capsys)
    assert_one_line_error(rc, err, d_in / "missing.urdf", "not found")
    assert_no_output(d_out)


def test_unknown_builtin_robot_names_the_rig_file(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", edit_rig("builtin:franka_panda", "builtin:nope"))
    rc, _, err = run_cli(COMMANDS["rays"](rig, None, d_out), capsys)
    assert_one_line_error(rc, err, rig, "robot.urdf", "nope")
    assert_no_output(d_out)


# ---- bad command lines -----------------------------------------------------------------------

@pytest.mark.parametrize("command", ["wrist-poses", "rays"])
def test_unknown_camera(command, dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    argv = COMMANDS[command](rig, log, d_out)
    argv[argv.index("--camera") + 1] = "nope"
    rc, _, err = run_cli(argv, capsys)
    assert_one_line_error(rc, err, rig, "'nope'", "fixed", "wrist")
    assert_no_output(d_out)


def test_perturb_unknown_camera(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "noisy.yaml"
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", out, "--camera", "nope", "--rot-deg", 1], capsys)
    assert_one_line_error(rc, err, rig, "'nope'")
    assert_no_output(d_out, out)


def test_perturb_unknown_camera_names_file_once(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", d_out / "n.yaml", "--camera", "nope"], capsys)
    line = assert_one_line_error(rc, err, rig)
    assert line.count(str(rig)) == 1, line


def test_wrist_poses_on_fixed_camera(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    out = d_out / "fixed.tum"
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "fixed", "--joints", log, "--out", out],
                         capsys)
    assert_one_line_error(rc, err, rig, "'fixed'", "fixed")
    assert_no_output(d_out, out)


def test_rays_mounted_camera_without_joints(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "rays.npy"
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "wrist", "--out", out], capsys)
    assert_one_line_error(rc, err, rig, "'wrist'", "--joints")
    assert_no_output(d_out, out)


@pytest.mark.parametrize("size", [100, 0, -32])
def test_rays_image_size_not_multiple_of_32(size, dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "rays.npy"
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--image-size", size, "--out", out],
                         capsys)
    assert_one_line_error(rc, err, "--image-size", "32", str(size))
    assert_no_output(d_out, out)


@pytest.mark.parametrize("flag, value", [("--rot-deg", -1), ("--trans-mm", -5), ("--focal-pct", -1),
                                         ("--principal-px", -2), ("--focal-pct", 100), ("--rot-deg", "nan")])
def test_perturb_bad_magnitude(flag, value, dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "noisy.yaml"
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", out, f"{flag}={value}"], capsys)
    key = flag.lstrip("-").replace("-", "_")
    line = assert_one_line_error(rc, err)
    assert key in line or flag in line, line
    assert_no_output(d_out, out)
    assert rig.read_text() == RIG_TEXT


@pytest.mark.parametrize("spelling", ["same", "dotdot", "relative"])
def test_perturb_refuses_to_overwrite_its_input(spelling, dirs, capsys, monkeypatch):
    d_in, _ = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    before = rig.read_bytes()
    listing = sorted(p.name for p in d_in.iterdir())
    out = {"same": rig, "dotdot": d_in / ".." / "in" / "rig.yaml", "relative": Path("rig.yaml")}[spelling]
    monkeypatch.chdir(d_in)
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", out, "--rot-deg", 1, "--seed", 1], capsys)
    assert_one_line_error(rc, err, "rig.yaml", "overwrite")
    assert rig.read_bytes() == before
    assert sorted(p.name for p in d_in.iterdir()) == listing  # no temporary left beside it


def test_wrist_poses_refuses_to_overwrite_the_log(dirs, capsys):
    d_in, _ = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", log, "--out", log],
                         capsys)
    assert_one_line_error(rc, err, "log.csv", "overwrite")
    assert log.read_bytes() == LOG_TEXT.encode() and rig.read_bytes() == RIG_TEXT.encode()
    assert sorted(p.name for p in d_in.iterdir()) == ["log.csv", "rig.yaml"]


def test_times_and_sizes_beyond_any_real_one_are_one_line(dirs, capsys):
    """A clock offset of 1e20 s or a log time of 1e400 raised decimal.InvalidOperation; a log in
    nanoseconds is said to be one; an --image-size of millions of pixels tried to allocate 75 GiB."""
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", LOG_TEXT)
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", log,
                          "--time-offset=1e20", "--out", d_out / "p.tum"], capsys)
    assert_one_line_error(rc, err, "--time-offset", "below 1e+11")
    lines = LOG_TEXT.splitlines()
    header, rows = lines[0], lines[1:]
    t_col = header.split(",").index("t")
    ns = [",".join(str(int(float(v) * 1e9) + 1_712_345_678_000_000_000) if k == t_col else v
                   for k, v in enumerate(r.split(","))) for r in rows]
    ns_log = write(d_in / "ns.csv", "\n".join([header, *ns]) + "\n")
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", ns_log, "--out",
                          d_out / "p.tum"], capsys)
    assert_one_line_error(rc, err, "ns.csv", "not a time in seconds", "nanoseconds?")
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--image-size", 3200000, "--out",
                          d_out / "r.npy"], capsys)
    assert_one_line_error(rc, err, "--image-size", "up to 8192")
    assert list(d_out.iterdir()) == []


def test_output_folder_missing(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    out = d_out / "no" / "such" / "rays.npy"
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--out", out], capsys)
    assert_one_line_error(rc, err, "no/such")
    assert_no_output(d_out)


def test_output_is_a_folder(dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    rc, _, err = run_cli(["rig", "rays", "--rig", rig, "--camera", "fixed", "--out", d_out], capsys)
    assert_one_line_error(rc, err, d_out, "folder")
    assert_no_output(d_out)


@pytest.mark.parametrize("argv, names", [
    (["rig", "wrist-poses", "--rig", "R", "--camera", "wrist", "--joints", "L"], ["--out"]),
    (["rig", "rays", "--camera", "fixed", "--out", "O"], ["--rig"]),
    (["rig", "perturb", "--rig", "R"], ["--out"]),
    (["rig", "rays", "--rig", "R", "--camera", "fixed", "--image-size", "abc", "--out", "O"], ["--image-size"]),
    (["rig", "perturb", "--rig", "R", "--out", "O", "--rot-deg", "one"], ["--rot-deg"]),
    (["rig", "rays", "--rig", "R", "--camera", "fixed", "--out", "O", "--bogus"], ["--bogus"]),
    (["rig", "no-such-command"], ["no-such-command"]),
])
def test_argparse_errors_are_one_line(argv, names, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(argv, capsys)
    assert_one_line_error(rc, err, *names)
    assert list(tmp_path.iterdir()) == []


# ---- bad joint logs --------------------------------------------------------------------------

DEG_LOG = log_with([LOG_LINES[0]] + [
    ",".join([row.split(",")[0]] + [f"{math.degrees(float(v)):.4f}" for v in row.split(",")[1:8]]
             + row.split(",")[8:])
    for row in LOG_LINES[1:]])
MISSING_COL_LOG = log_with([",".join(c for i, c in enumerate(line.split(",")) if i != 4) for line in LOG_LINES])
SHORT_ROW_LOG = log_with(LOG_LINES[:3] + [LOG_LINES[3].rsplit(",", 1)[0]] + LOG_LINES[4:])

# (id, log text or None for a missing file, strings the message must name besides the file)
BAD_LOGS = [
    ("missing", None, ["not found"]),
    ("empty", "", ["empty"]),
    ("not-text", b"\xff\xfe\x00t,panda", []),
    ("header-only", LOG_LINES[0] + "\n", ["no rows"]),
    ("missing-column", MISSING_COL_LOG, ["panda_joint4"]),
    ("missing-t", log_with([LOG_LINES[0].replace("t,", "time,", 1)] + LOG_LINES[1:]), ["column", "t"]),
    ("wrong-field-count", SHORT_ROW_LOG, ["line 4"]),
    ("non-monotonic-time", log_set_cell(5, "t", "0.15"), ["line 5", "t"]),
    ("repeated-time", log_set_cell(5, "t", "0.2"), ["line 5"]),
    ("nan-joint", log_set_cell(3, "panda_joint3", "nan"), ["line 3", "panda_joint3"]),
    ("inf-joint", log_set_cell(3, "panda_joint2", "inf"), ["line 3", "panda_joint2"]),
    ("empty-cell", log_set_cell(6, "panda_joint6", ""), ["line 6", "panda_joint6"]),
    ("non-numeric", log_set_cell(4, "panda_joint1", "abc"), ["line 4", "panda_joint1", "abc"]),
    ("degrees", DEG_LOG, ["line 2", "panda_joint2", "radians"]),  # -45 deg is far outside
]


@pytest.mark.parametrize("command", ["wrist-poses", "rays"])
@pytest.mark.parametrize("case, text, names", BAD_LOGS, ids=[c[0] for c in BAD_LOGS])
def test_bad_joint_log(case, text, names, command, dirs, capsys):
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = d_in / "log.csv"
    if isinstance(text, bytes):
        log.write_bytes(text)
    elif text is not None:
        write(log, text)
    if command == "wrist-poses":
        argv = ["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", log, "--out", d_out / "w.tum"]
    else:
        argv = ["rig", "rays", "--rig", rig, "--camera", "wrist", "--joints", log, "--out", d_out / "r.npy"]
    rc, _, err = run_cli(argv, capsys)
    assert_one_line_error(rc, err, log, *names)
    assert_no_output(d_out)
    assert rig.read_text() == RIG_TEXT
    if text is not None:
        assert log.read_bytes() == (text if isinstance(text, bytes) else text.encode())


def test_extra_columns_and_blank_lines_are_fine(dirs, capsys):
    """Other columns are ignored (gripper_m); blank lines are not rows."""
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    log = write(d_in / "log.csv", log_with(LOG_LINES[:3] + [""] + LOG_LINES[3:]))
    out = d_out / "w.tum"
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", log, "--out", out],
                         capsys)
    assert rc == 0, err
    assert len(out.read_text().splitlines()) == len(LOG_LINES) - 1


# ---- the real console script -----------------------------------------------------------------

def _console_script() -> str | None:
    beside = Path(sys.executable).with_name("anyview")
    if beside.is_file():
        return str(beside)
    return shutil.which("anyview")


def test_console_script_bad_input_exits_2_without_traceback(dirs):
    exe = _console_script()
    if exe is None:
        pytest.skip("the anyview console script is not installed")
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", edit_rig("width: 640", "width: 0"))
    out = d_out / "rays.npy"
    proc = subprocess.run([exe, "rig", "rays", "--rig", str(rig), "--camera", "fixed", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert str(rig) in lines[0] and "'fixed'" in lines[0] and "width" in lines[0]
    assert_no_output(d_out, out)


def test_perturb_names_the_flag_it_refuses(dirs, capsys):
    """A negative seed is the flag's fault, not the rig file's; an exact rotation beyond 180 deg is refused."""
    d_in, d_out = dirs
    rig = write(d_in / "rig.yaml", RIG_TEXT)
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", d_out / "a.yaml", "--seed", -1], capsys)
    assert "rig.yaml" not in assert_one_line_error(rc, err, "--seed must be a non-negative integer")
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", d_out / "a.yaml", "--rot-deg", 400], capsys)
    assert_one_line_error(rc, err, "--rot-deg must be at most 180")
    # a shift that leaves the image writes a rig that no command would read back
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", d_out / "a.yaml", "--principal-px", 1000], capsys)
    assert_one_line_error(rc, err, "camera 'fixed'", "--principal-px 1000 moves the principal point", "outside the 640x480")
    rc, _, err = run_cli(["rig", "perturb", "--rig", rig, "--out", d_out / "a.yaml", "--principal-px", 3], capsys)
    assert rc == 0, err
    (d_out / "a.yaml").unlink()
    assert not list(d_out.iterdir())
