"""Exact times in joint logs, joints interpolated at given times, and ``rig wrist-poses --time-offset``."""

from __future__ import annotations

import re
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from clitools import assert_one_line_error, run_cli

from rigtools.errors import InputError
from rigtools.io import read_tum
from rigtools.logs import absolute_time_text, frame_index_hint, joints_at, read_joint_log
from rigtools.rig import load_rig

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_RIG = REPO / "examples" / "franka_rig.yaml"
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
T0 = Decimal("1712345678.123456789")


def write_log(path, t_rel_s, q):
    lines = ["t," + ",".join(JOINTS)]
    lines += [f"{T0 + Decimal(f'{t:.9f}')}," + ",".join(f"{v:.12f}" for v in row) for t, row in zip(t_rel_s, q)]
    path.write_text("\n".join(lines) + "\n")
    return path


def moving_q(t_s):
    t = np.asarray(t_s).reshape(-1, 1)
    return np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]) + 0.3 * np.sin(np.array([1, 2, 3, 1, 2, 3, 1]) * t)


def test_unix_times_keep_nanoseconds(tmp_path):
    t = np.array([0.0, 0.010000001, 0.020000002, 0.5])
    log = read_joint_log(write_log(tmp_path / "log.csv", t, moving_q(t)), joint_names=JOINTS)
    assert log.t_ref_s == 1712345678
    assert np.allclose(log.t_s - log.t_s[0], t, atol=1e-15, rtol=0)     # 1 ns steps survive
    assert absolute_time_text(log.t_s[1], log.t_ref_s) == "1712345678.133456790"
    naive = np.array([float(T0 + Decimal(f"{x:.9f}")) for x in t])     # float64 at 1.7e9: 2.4e-7 s
    assert np.abs((naive - naive[0]) - t).max() > 1e-8


def test_joints_at_interpolates_and_refuses_extrapolation(tmp_path):
    t = np.arange(0, 2.001, 0.01)
    log = read_joint_log(write_log(tmp_path / "log.csv", t, moving_q(t)), joint_names=JOINTS)
    t0 = log.t_s[0]
    tq = t0 + np.array([0.005, 0.7777, 1.0, 1.999])
    q = joints_at(log, tq)
    assert q.shape == (4, 7)
    assert np.abs(q - moving_q(tq - t0)).max() < 9 * 0.3 * 0.01 ** 2 / 8 + 1e-9   # |q''| <= 0.3 * 3^2
    assert np.array_equal(q[2], log.q[100])                                        # a row's time: that row
    with pytest.raises(InputError, match=r"log.csv.*1712345680\.1[0-9]* s \(robot clock\) is outside"):
        joints_at(log, [t0 + 2.01])
    with pytest.raises(InputError, match="outside"):
        joints_at(log, [t0 - 1e-6])


def test_wrist_poses_time_offset_shifts_times_to_the_camera_clock(tmp_path, capsys):
    t = np.arange(0, 1.001, 0.1)
    log = write_log(tmp_path / "log.csv", t, moving_q(t))
    outs = {}
    for offset in ("0", "0.04", "-0.04"):
        out = tmp_path / f"w{offset}.tum"
        rc, stdout, err = run_cli(["rig", "wrist-poses", "--rig", EXAMPLE_RIG, "--camera", "wrist", "--joints", log,
                                   "--out", out, "--time-offset", offset], capsys)
        assert rc == 0, err
        outs[offset] = out.read_text().splitlines()
    first = [line.split()[0] for line in outs["0"]]
    assert first[0] == "1712345678.123456789"                      # Unix time written back exactly
    assert [line.split()[0] for line in outs["0.04"]][0] == "1712345678.163456789"   # camera clock = robot + 0.04
    assert [line.split()[0] for line in outs["-0.04"]][0] == "1712345678.083456789"
    for a, b in zip(outs["0"], outs["0.04"]):
        assert a.split()[1:] == b.split()[1:]                        # the same poses, at shifted times
    _, rows = read_tum(tmp_path / "w0.04.tum")
    rig = load_rig(EXAMPLE_RIG)
    assert np.allclose(rows[:, :3], rig.T_world_cam("wrist", moving_q(t))[:, :3, 3], atol=1e-9)


def test_wrist_poses_refuses_a_camera_without_t_link_cam(tmp_path, capsys):
    text = EXAMPLE_RIG.read_text()
    start = text.index("    T_link_cam:")
    rig = tmp_path / "rig.yaml"
    rig.write_text(text[:start] + "\n".join(text[start:].splitlines()[5:]) + "\n")
    t = np.arange(0, 1.001, 0.1)
    log = write_log(tmp_path / "log.csv", t, moving_q(t))
    out = tmp_path / "w.tum"
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", rig, "--camera", "wrist", "--joints", log, "--out", out],
                         capsys)
    assert_one_line_error(rc, err, "rig.yaml", "no T_link_cam yet")
    assert not out.exists()


# ---- times in another unit than seconds are asked for, never read as seconds --------------------

def _log_text(t_texts, extra=None) -> str:
    head = "t," + ",".join(JOINTS) + ("," + extra[0] if extra else "")
    q = moving_q(np.arange(len(t_texts)) * 0.01)
    return "\n".join([head] + [f"{t}," + ",".join(f"{v:.9f}" for v in row) + (f",{extra[1](k)}" if extra else "")
                               for k, (t, row) in enumerate(zip(t_texts, q))]) + "\n"


@pytest.mark.parametrize("scale, hint", [(10**3, "milliseconds? divide by 1e3"), (10**6, "microseconds? divide by 1e6"),
                                         (10**9, "nanoseconds? divide by 1e9")], ids=["ms", "us", "ns"])
def test_unix_times_in_ms_us_ns_are_refused_by_every_reader(tmp_path, scale, hint):
    """Unix time is 1.7e9 s: 1.7e12 ms, 1.7e15 us, 1.7e18 ns. Each is refused, its unit named, by the
    exact reader (read_joint_log) and the float one (read_joint_table: import-folder's joints.csv)."""
    from rigtools.logs import read_joint_table

    texts = [str(1_712_345_678_000 * scale // 1000 + k * 10 * scale // 1000) for k in range(5)]
    path = tmp_path / "log.csv"
    path.write_text(_log_text(texts))
    for read in (read_joint_log, read_joint_table):
        with pytest.raises(InputError, match=re.escape(f"log.csv: line 2, column t: {texts[0]} is not a time in "
                                                       f"seconds (at most 1e+11 s; {hint})")):
            read(path, joint_names=JOINTS)


def test_wrist_poses_refuses_a_log_in_relative_milliseconds(tmp_path, capsys):
    """t = 0, 100, 200 ... (ms at 10 Hz) read as seconds wrote TUM rows 100 s apart; the same log in
    seconds, and a capture CSV (column image) whose rows are seconds apart, are read."""
    out = tmp_path / "w.tum"
    ms = tmp_path / "ms.csv"
    ms.write_text(_log_text([str(100 * k) for k in range(6)]))
    rc, _, err = run_cli(["rig", "wrist-poses", "--rig", EXAMPLE_RIG, "--camera", "wrist", "--joints", ms,
                          "--out", out], capsys)
    line = assert_one_line_error(rc, err, "ms.csv")
    assert line.endswith("ms.csv: column t: rows are 100 s apart (median), in whole numbers, more than the 0.5 s of any "
                         "continuous joint log (robots log at 10-1000 Hz): is t in milliseconds? divide it by 1000 (t "
                         "is in seconds)")
    assert not out.exists()
    s = tmp_path / "s.csv"
    s.write_text(_log_text([f"{0.1 * k:.1f}" for k in range(6)]))
    slow = tmp_path / "slow.csv"                 # a slow log in seconds (0.8 Hz): fractional times, read
    slow.write_text(_log_text([f"{1712345678.25 + 1.25 * k:.2f}" for k in range(6)]))
    captures = tmp_path / "captures.csv"
    captures.write_text(_log_text([str(5 * k) for k in range(6)], extra=("image", lambda k: f"{k}.png")))
    for log in (s, slow, captures):
        rc, _, err = run_cli(["rig", "wrist-poses", "--rig", EXAMPLE_RIG, "--camera", "wrist", "--joints", log,
                              "--out", out], capsys)
        assert rc == 0, err
        out.unlink()


def test_frame_index_names_are_told_from_capture_times():
    """``frame_index_hint``: consecutive whole numbers (000000.png, ...) are named; times are not."""
    hint = frame_index_hint([f"{k:06d}.png" for k in (2, 0, 1)])
    assert "look like frame indices (000000.png to 000002.png" in hint
    for names in (["1712345678.100000.png", "1712345679.100000.png"], ["0.png", "2.png"], ["000007.png"],
                  ["1712345678.png", "1712345679.png"]):
        assert frame_index_hint(names) == "", names
