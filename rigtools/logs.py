"""Robot logs: joint-position CSVs and pose logs (CONTRACT.md "Robot logs").

A joint log is a CSV with a header, a column ``t`` (seconds) and one column per joint named as in
the URDF; other columns are ignored. Hand-eye capture files share the reader, with a text column
``image`` instead of (or besides) ``t``. Hand-eye pose files (``read_pose_table``) give
``T_world_link`` per image in one of the layouts of ``POSE_FORMATS``. Every problem names the
file, the row and the column.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from decimal import ROUND_FLOOR, Decimal, InvalidOperation
from pathlib import Path
from typing import Literal

import numpy as np

from .errors import InputError
from .robot import JOINT_LIMIT_TOL


@dataclass(frozen=True, eq=False)
class JointTable:
    """Rows of a joint CSV.

    Attributes:
        joint_names: (n,) the joint columns read, in the order asked for.
        q: (N, n) joint positions, float64.
        t_s: (N,) timestamps in seconds, or None when the table has no time column; relative to
            ``t_ref_s`` (``read_joint_log``) or as written (``read_joint_table``, ``t_ref_s`` 0).
        text: text columns asked for, each a list of N strings.
        rows: (N,) 1-based line numbers in the file (the header is line 1), for messages.
        t_ref_s: a whole number of seconds subtracted from the file's times before any arithmetic
            (Unix times, ~1.7e9 s, resolve only 2.4e-7 s in float64; their differences keep ~1e-15 s).
        source: the file read, for messages.
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    t_s: np.ndarray | None
    text: dict[str, list[str]]
    rows: np.ndarray
    t_ref_s: int = 0
    source: Path | None = None

    def __len__(self) -> int:
        return len(self.q)


def _read_csv(path: Path, *, delimiter: str = ",") -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Header and non-blank rows (1-based line number, fields) of a CSV file (a UTF-8 byte-order mark, as
    spreadsheets write, skipped).

    Raises:
        InputError: missing or unreadable file, no header, a column named twice, no rows.
    """
    if not path.is_file():
        raise InputError("file not found", source=path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            lines = list(csv.reader(f, delimiter=delimiter))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"not a readable CSV file ({exc})", source=path) from None
    lines = [(i, row) for i, row in enumerate(lines, start=1) if any(c.strip() for c in row)]
    if not lines:
        raise InputError("is empty; expected a header line and one row per sample", source=path)
    header = [h.strip() for h in lines[0][1]]
    twice = next((h for k, h in enumerate(header) if h and h in header[:k]), None)
    if twice is not None:
        where = [str(k + 1) for k, h in enumerate(header) if h == twice]
        raise InputError(f"the header names column {twice} twice (fields {', '.join(where)}): which one is meant is "
                         "not clear", source=path)
    if len(lines) < 2:
        raise InputError("has a header but no rows", source=path)
    return header, lines[1:]


def csv_header(path: str | Path) -> list[str]:
    """The header fields of a CSV file (checked as ``_read_csv`` does: exists, has rows)."""
    return _read_csv(Path(path))[0]


def _columns(path: Path, header: list[str], body: list[tuple[int, list[str]]], numeric: list[str],
             text_columns: tuple[str, ...] | list[str]) -> tuple[np.ndarray, dict[str, list[str]]]:
    """The ``numeric`` columns as an (N, len(numeric)) float64 array and the text columns as strings."""
    col = {name: header.index(name) for name in list(numeric) + list(text_columns)}
    values = np.empty((len(body), len(numeric)))
    text: dict[str, list[str]] = {c: [] for c in text_columns}
    for r, (lineno, row) in enumerate(body):
        if len(row) != len(header):
            raise InputError(f"line {lineno}: {len(row)} fields, the header has {len(header)}", source=path)
        for k, name in enumerate(numeric):
            cell = row[col[name]].strip()
            try:
                v = float(cell)
            except ValueError:
                raise InputError(f"line {lineno}, column {name}: '{cell}' is not a number", source=path) from None
            if not np.isfinite(v):
                raise InputError(f"line {lineno}, column {name}: value is {cell} (NaN or infinite)", source=path)
            values[r, k] = v
        for c in text_columns:
            text[c].append(row[col[c]].strip())
    return values, text


def read_joint_table(path: str | Path, *, joint_names: list[str], time_column: str | None = "t",
                     text_columns: tuple[str, ...] = (), limits: np.ndarray | None = None) -> JointTable:
    """Read and validate a joint CSV.

    Args:
        path: the CSV file.
        joint_names: joint columns required (URDF names), in the order wanted.
        time_column: name of the time column (seconds, strictly increasing), or None for none.
        text_columns: further required columns kept as text (e.g. ``image``).
        limits: optional (n, 2) joint limits; values beyond them by more than 1e-3 are rejected
            (a log in degrees lands there).

    Raises:
        InputError: missing file or column, a row with the wrong number of fields, a value that is
            not a number or is NaN, non-increasing time, a value outside the limits, no rows.
    """
    path = Path(path)
    header, body = _read_csv(path)
    numeric = ([time_column] if time_column else []) + list(joint_names)
    missing = [c for c in numeric + list(text_columns) if c not in header]
    if missing:
        raise InputError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"(header has: {', '.join(header)})", source=path)
    values, text = _columns(path, header, body, numeric, text_columns)
    rows = np.array([lineno for lineno, _ in body])
    t_s, q = (values[:, 0], values[:, 1:]) if time_column else (None, values)
    check_joint_rows(q, joint_names=joint_names, rows=rows, t_s=t_s, time_column=time_column, limits=limits,
                     source=path)
    return JointTable(tuple(joint_names), q, t_s, text, rows)


def check_joint_rows(q: np.ndarray, *, joint_names, rows, t_s: np.ndarray | None = None, time_column: str | None = "t",
                     limits: np.ndarray | None = None, row_word: str = "line", source: str | Path | None = None) -> None:
    """The checks of recorded joint positions, shared by every reader of them (joint CSVs, LeRobot
    states): finite numbers, times in seconds (``check_seconds``) that strictly increase, positions
    within the joint limits.

    Args:
        q: (N, n) joint positions; joint_names: (n,) their column names, for messages.
        rows: (N,) each row's number in the source (a CSV line, a recording's frame index),
            named ``row_word`` (``line``; e.g. ``episode 3, frame`` in a recording).
        t_s: (N,) times in seconds as written (not relative), or None; ``time_column`` their column's name.
        limits: optional (n, 2) joint limits; values beyond them by more than 1e-3 are rejected
            (a log in degrees lands there).

    Raises:
        InputError: naming the source, the row and the column.
    """
    where = lambda r, column: f"{row_word} {rows[r]}, column {column}"  # noqa: E731
    for values, names in ((q, joint_names), (None if t_s is None else t_s[:, None], [time_column])):
        if values is not None and not np.all(np.isfinite(values)):
            r, k = np.argwhere(~np.isfinite(values))[0]
            raise InputError(f"{where(r, names[k])}: value is {values[r, k]} (NaN or infinite)", source=source)
    if t_s is not None:
        big = np.nonzero(np.abs(t_s) >= MAX_TIME_S)[0]
        if len(big):
            check_seconds(t_s[big[0]], text=np.format_float_positional(t_s[big[0]], trim="-"),
                          where=where(big[0], time_column), source=source)
        bad = np.nonzero(np.diff(t_s) <= 0)[0]
        if len(bad):
            i = bad[0] + 1
            raise InputError(f"{where(i, time_column)}: time {t_s[i]:g} s does not increase (previous row has "
                             f"{t_s[i - 1]:g} s)", source=source)
    if limits is not None:
        limits = np.asarray(limits, dtype=np.float64)
        lo = q < limits[:, 0] - JOINT_LIMIT_TOL
        hi = q > limits[:, 1] + JOINT_LIMIT_TOL
        if np.any(lo | hi):
            r, k = np.argwhere(lo | hi)[0]
            raise InputError(f"{where(r, joint_names[k])}: {q[r, k]:g} is outside the joint limits "
                             f"[{limits[k, 0]:g}, {limits[k, 1]:g}] (joint positions are in radians)", source=source)


# ---- exact times ----------------------------------------------------------------------------

TIMESTAMP_NAME = re.compile(r"[0-9]+(\.[0-9]+)?")   # an image named by its time in seconds: 12.345678.png


def frame_index_hint(names: list[str]) -> str:
    """A refusal's note when image file names look like frame indices (``000000.png``, ``000001.png``,
    ...: whole numbers, consecutive) rather than capture times, else ``""``: such names parse as
    times (0 s, 1 s, ...) and pair each image with the joints at the wrong moment.

    Args:
        names: image file names (with their suffix).
    """
    if len(names) < 2 or not all(re.fullmatch(r"[0-9]+", Path(n).stem) for n in names):
        return ""
    named = sorted(names, key=lambda n: int(Path(n).stem))
    index = np.array([int(Path(n).stem) for n in named])
    # small: a frame counter, not whole seconds of Unix time (1.7e9) or of a relative clock's long run
    if np.any(np.diff(index) != 1) or index[-1] >= 1_000_000:
        return ""
    return (f"; the image names look like frame indices ({named[0]} to {named[-1]}: consecutive whole numbers), "
            "not capture times in seconds: name each image by its capture time (camera clock)")


def reference_time_s(texts) -> int:
    """The whole seconds of the earliest of ``texts`` (decimal numbers): the time reference."""
    return int(min(Decimal(t) for t in texts).to_integral_value(rounding=ROUND_FLOOR))


def relative_time_s(text: str, t_ref_s: int) -> float:
    """``float(text) - t_ref_s`` computed exactly in decimal, then rounded once to float64."""
    return float(Decimal(text) - t_ref_s)


# Times and clock offsets are seconds below this: Unix time is 1.7e9 s (1e11 s is the year 5138); a log
# in milliseconds, microseconds or nanoseconds is 1.7e12, 1.7e15 or 1.7e18 and would pass every other
# check (decimal text keeps its digits) to be read 1e3-1e9 times too slow, or fail late and unclearly.
MAX_TIME_S = 1e11
# what a time of at least MAX_TIME_S is, by its size (Unix time now is 1.7e12 ms, 1.7e15 us, 1.7e18 ns)
TIME_UNIT_HINTS = ((1e17, "nanoseconds? divide by 1e9"), (1e14, "microseconds? divide by 1e6"),
                   (MAX_TIME_S, "milliseconds? divide by 1e3"))
# A continuous joint log (the stream a trajectory is computed from, not one row per capture) has rows
# at most this far apart, median: controllers stream at 100-1000 Hz (libfranka 1 kHz, UR RTDE 500 Hz,
# KUKA RSI / ABB EGM 250 Hz), ROS joint_states at 30-1000 Hz, LeRobot at 10-30 fps: 1-100 ms. The same
# log in milliseconds has rows 1-100 "s" apart, so 0.5 s catches every rate up to 2 kHz (libfranka's
# 1 kHz is exactly 1 "s"), and refuses only a log in seconds slower than 2 Hz, which cannot follow a
# moving arm (linear interpolation errs q'' dt^2 / 8: 0.03 rad at 1 rad/s^2). Capture logs, one row
# per capture seconds apart, are never held to it.
CONTINUOUS_LOG_MAX_STEP_S = 0.5


def check_seconds(value, *, text: str, where: str, source: str | Path | None = None) -> None:
    """Refuse a time of ``MAX_TIME_S`` or more (``value``, as written ``text``): not seconds.

    Raises:
        InputError: ``where`` (e.g. ``line 2, column t``) with the unit its size suggests.
    """
    size = abs(float(value))
    if size >= MAX_TIME_S:
        hint = next(h for bound, h in TIME_UNIT_HINTS if size >= bound)
        raise InputError(f"{where}: {text} is not a time in seconds (at most {MAX_TIME_S:.0e} s; {hint})",
                         source=source)


def check_row_spacing(t_s: np.ndarray, *, max_median_step_s: float | None, column: str | None = "t",
                      source: str | Path | None = None) -> None:
    """Refuse a continuous log whose rows are a median more than ``max_median_step_s`` apart (None:
    no bound), e.g. ``CONTINUOUS_LOG_MAX_STEP_S``, in whole numbers only: its times are milliseconds
    read as seconds. A slow log in seconds has fractional times and is read.

    The median, not the largest step: a log paused for a minute is still a continuous log.
    """
    if max_median_step_s is None or len(t_s) < 2:
        return
    step_s = float(np.median(np.diff(t_s)))
    whole = bool(np.all(np.asarray(t_s) == np.round(t_s)))
    if step_s > max_median_step_s and whole:
        raise InputError(f"column {column}: rows are {step_s:g} s apart (median), in whole numbers, more than the "
                         f"{max_median_step_s:g} s of any continuous joint log (robots log at 10-1000 Hz): is "
                         f"{column} in milliseconds? divide it by 1000 ({column} is in seconds)", source=source)


def absolute_time_text(t_s: float, t_ref_s: int, *, digits: int = 9) -> str:
    """``t_ref_s + t_s`` as decimal text with ``digits`` decimals, without a float64 sum."""
    return f"{Decimal(t_ref_s) + Decimal(float(t_s)).quantize(Decimal(1).scaleb(-digits)):.{digits}f}"


def read_joint_log(path: str | Path, *, joint_names: list[str], limits: np.ndarray | None = None,
                   time_column: str = "t", t_ref_s: int | None = None,
                   max_median_step_s: float | None = None) -> JointTable:
    """Read a joint log (CONTRACT.md "Robot logs") with exact times.

    The time column is parsed as decimal text and ``t_ref_s`` (default: the whole seconds of the
    first row) subtracted before it becomes float64, so Unix times keep sub-microsecond resolution.

    Args:
        path: the CSV file.
        joint_names: joint columns required (URDF names), in the order wanted.
        limits: optional (n, 2) joint limits (see ``read_joint_table``).
        time_column: the time column (seconds, strictly increasing).
        t_ref_s: the time reference to use (e.g. shared with a session's images).
        max_median_step_s: for a continuous log (e.g. ``CONTINUOUS_LOG_MAX_STEP_S``), the largest
            median time between rows (``check_row_spacing``); a file with a column ``image`` is a
            capture log (one row per capture, seconds apart) and is not held to it. None: no bound.

    Returns:
        The table; ``t_s`` (N,) relative to ``t_ref_s``.

    Raises:
        InputError: as ``read_joint_table``; a time that is not a number, not in seconds
            (``check_seconds``), does not increase, or (with ``max_median_step_s``) rows too far apart.
    """
    path = Path(path)
    table = read_joint_table(path, joint_names=joint_names, time_column=None, text_columns=(time_column,),
                             limits=limits)
    texts = table.text[time_column]
    for text, line in zip(texts, table.rows):
        try:
            ok = Decimal(text).is_finite()
        except InvalidOperation:
            ok = False
        if not ok:
            raise InputError(f"line {line}, column {time_column}: '{text}' is not a number", source=path)
        check_seconds(Decimal(text), text=text, where=f"line {line}, column {time_column}", source=path)
    ref = reference_time_s(texts[:1]) if t_ref_s is None else int(t_ref_s)
    t_s = np.array([relative_time_s(x, ref) for x in texts])
    bad = np.nonzero(np.diff(t_s) <= 0)[0]
    if len(bad):
        i = bad[0] + 1
        raise InputError(f"line {table.rows[i]}, column {time_column}: time {texts[i]} s does not increase "
                         f"(previous row has {texts[i - 1]} s)", source=path)
    if max_median_step_s is not None and "image" not in csv_header(path):     # a capture log may be seconds apart
        check_row_spacing(t_s, max_median_step_s=max_median_step_s, column=time_column, source=path)
    return JointTable(table.joint_names, table.q, t_s, {}, table.rows, t_ref_s=ref, source=path)


def first_outside_span(log: JointTable, t_robot_s: np.ndarray) -> int | None:
    """Index of the first of ``t_robot_s`` (M,) outside the log's time span, or None."""
    if log.t_s is None:
        raise ValueError("a joint log with a time column is needed")
    t = np.asarray(t_robot_s, dtype=np.float64).reshape(-1)
    outside = (t < log.t_s[0]) | (t > log.t_s[-1])
    return int(np.argmax(outside)) if np.any(outside) else None


def joints_at(log: JointTable, t_robot_s: np.ndarray) -> np.ndarray:
    """Joint positions interpolated at robot-clock times (relative to ``log.t_ref_s``).

    Linear per joint between the two neighbouring rows: right for revolute joints with limits
    inside (-pi, pi) such as the Panda's (no wrap-around), and at a log rate of 100 Hz or more
    the error of a smooth motion is second order (``q'' dt^2 / 8``: 1e-5 rad at 1 rad/s^2, 10 ms).

    Args:
        log: a joint log with times (``read_joint_log``).
        t_robot_s: (M,) query times in the robot's clock; to place an image stamped ``t_cam`` by a
            camera whose clock runs ``offset`` ahead of the robot's (camera minus robot), pass
            ``t_cam - offset``.

    Returns:
        (M, n) joint positions; a query equal to a row's time returns that row exactly.

    Raises:
        InputError: a query outside the log's time span (no extrapolation), naming the log.
    """
    t = np.asarray(t_robot_s, dtype=np.float64).reshape(-1)
    k = first_outside_span(log, t)
    if k is not None:
        raise InputError(f"time {absolute_time_text(t[k], log.t_ref_s, digits=6)} s (robot clock) is outside the "
                         f"joint log's span [{absolute_time_text(log.t_s[0], log.t_ref_s, digits=6)}, "
                         f"{absolute_time_text(log.t_s[-1], log.t_ref_s, digits=6)}] s", source=log.source)
    return np.stack([np.interp(t, log.t_s, log.q[:, j]) for j in range(log.q.shape[1])], axis=-1) \
        if log.q.shape[1] else np.zeros((len(t), 0))


# ---- pose logs ------------------------------------------------------------------------------

PoseFormat = Literal["xyzq", "matrix4x4", "libfranka", "xyzeuler", "xyzrotvec", "tum"]
POSE_FORMATS: dict[str, str] = {
    "xyzq": "CSV columns image,x,y,z,qx,qy,qz,qw (quaternion x y z w, either sign; other columns ignored)",
    "matrix4x4": "CSV: column image plus 16 numbers, the 4x4 matrix row-major (ROS tf, RoboDK, most vendors)",
    "libfranka": "CSV: column image plus 16 numbers, the 4x4 matrix column-major (libfranka's O_T_EE)",
    "xyzeuler": "CSV: column image plus x,y,z and three angles about the axes named by --euler, in that order "
                "(lower case: fixed axes, e.g. xyz = R = Rz Ry Rx; upper case: moving axes, e.g. KUKA's ZYX A,B,C)",
    "xyzrotvec": "CSV: column image plus x,y,z,rx,ry,rz with a rotation vector (a UR's getActualTCPPose)",
    "tum": "TUM trajectory 't x y z qx qy qz qw' (space separated, # comments); images are named by their "
           "timestamp in seconds (1305031102.175304.png) and get the pose interpolated at that time",
}
POSE_COLUMNS = {"matrix4x4": 16, "libfranka": 16, "xyzeuler": 6, "xyzrotvec": 6}
ROTATION_TOL = 1e-3        # logs print 6-9 digits: a looser check than rig files, then projected
TRANSLATION_UNITS = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": np.pi / 180}


@dataclass(frozen=True, eq=False)
class PoseTable:
    """Rows of a pose log, one per image.

    Attributes:
        images: (N,) image file names.
        T_world_link: (N, 4, 4) link poses in the robot base frame (metres), float64.
        rows: (N,) 1-based line numbers in the file, for messages.
        values: (N, k) the numbers as written, in the layout's column order (``poses_from_values``),
            so a caller can read them again in other units; None for ``tum``.
    """

    images: list[str]
    T_world_link: np.ndarray
    rows: np.ndarray
    values: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.images)


def _rotation_from_matrix(M: np.ndarray, *, path: Path | None, line: int, fmt: str,
                          row_word: str = "line") -> np.ndarray:
    """A 4x4 from a log, checked (bottom row, orthonormal, det +1) and projected onto SO(3)."""
    from .se3 import project_to_so3

    other = {"matrix4x4": "libfranka", "libfranka": "matrix4x4"}[fmt]
    order = "row-major" if fmt == "matrix4x4" else "column-major"
    if np.max(np.abs(M[3] - [0, 0, 0, 1])) > ROTATION_TOL:
        raise InputError(f"{row_word} {line}: the bottom row read {order} is {np.round(M[3], 6).tolist()}, not "
                         "[0, 0, 0, 1] "
                         f"(is the matrix stored the other way? try --pose-format {other})", source=path)
    R = M[:3, :3]
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > ROTATION_TOL or np.linalg.det(R) < 0:
        what = f"max |R^T R - I| = {err:.3g}" if err > ROTATION_TOL else "det R = -1 (a reflection)"
        raise InputError(f"{row_word} {line}: the rotation part is not a rotation ({what})", source=path)
    out = M.copy()
    out[:3, :3] = project_to_so3(R)
    return out


def pose_units(fmt: str, units: tuple[str, str] | str | None, *,
               format_flag: str = "--pose-format") -> tuple[str, str]:
    """The (length, angle) unit names a pose log of layout ``fmt`` is read in: ``units`` checked,
    else metres and, for ``xyzrotvec`` (a rotation vector is radians by definition), radians.

    ``xyzeuler`` has no default angle unit: Euler angles are logged in degrees (KUKA, ABB) as often
    as in radians (ROS), and the numbers cannot tell which (1.2 is either), so it must be given.

    Args:
        fmt: the layout (``POSE_FORMATS``); units: ``(length, angle)`` or ``"mm,deg"``, or None.
        format_flag: the flag that chose ``fmt`` (``--pose-format``, ``--state-format``), for messages.

    Raises:
        InputError: units not LENGTH,ANGLE of ``TRANSLATION_UNITS``, ``ANGLE_UNITS``; none for xyzeuler.
    """
    if units is None:
        if fmt == "xyzeuler":
            raise InputError(f"{format_flag} xyzeuler needs --units m,deg or m,rad (mm,... for positions in mm): "
                             "the angles' unit cannot be told from the numbers")
        return "m", "rad" if fmt == "xyzrotvec" else "deg"
    if isinstance(units, str):
        units = tuple(u.strip() for u in units.split(","))
    if len(units) != 2 or units[0] not in TRANSLATION_UNITS or units[1] not in ANGLE_UNITS:
        raise InputError(f"--units must be LENGTH,ANGLE with LENGTH in {'|'.join(TRANSLATION_UNITS)} and ANGLE in "
                         f"{'|'.join(ANGLE_UNITS)} (e.g. mm,deg), got {','.join(units)!r}")
    return units[0], units[1]


# No link of a lab robot is this far from the world origin: a Panda reaches 0.855 m, the largest
# industrial arms 3-4.7 m, and a world frame that is not the robot base (a motion-capture room's origin)
# lies within the building. Positions in mm read as metres are 1000x too far: a TCP 0.1-1 m from the
# base lands 100-1000 m out, and any link 50 mm or more from the origin lands beyond this bound.
MAX_REACH_M = 50.0
# Angles in radians are within a turn (robots report them wrapped); degrees read as radians exceed it
# as soon as one angle is over 6.3 deg.
MAX_ANGLE_RAD = 2 * np.pi + 1e-6


def _check_pose_units(values: np.ndarray, T: np.ndarray, *, fmt: str, units: tuple[str, str], where,
                      link: str | None, source: Path | None) -> None:
    """Refuse poses whose numbers say the units are not ``units``: a position beyond ``MAX_REACH_M``
    (mm read as m), a rotation in radians beyond a turn (degrees read as radians).

    Args:
        values: (N, k) the rows as given; T: (N, 4, 4) the poses read from them in ``units``.
        where: row index -> its place for messages (``line 3``); link: whose pose, for messages.
    """
    length, angle = units
    if angle == "rad" and fmt in ("xyzeuler", "xyzrotvec"):
        size = np.abs(values[:, 3:6]) if fmt == "xyzeuler" else np.linalg.norm(values[:, 3:6], axis=1)[:, None]
        beyond = np.argwhere(size > MAX_ANGLE_RAD)
        if len(beyond):
            r, k = beyond[0]
            what = "an angle" if fmt == "xyzeuler" else "the rotation vector's angle"
            raise InputError(f"{where(r)}: {what} is {size[r, k]:.4g} rad, more than a turn: are the angles in "
                             f"degrees? give --units {length},deg", source=source)
    distance_m = np.linalg.norm(T[:, :3, 3], axis=1)
    if np.any(distance_m > MAX_REACH_M):
        r = int(np.argmax(distance_m > MAX_REACH_M))
        who = link or "the pose's position"
        fix = (f"are the positions in mm? give --units mm,{angle}" if length == "m" else
               f"is it in the robot base frame, and in {length} (--units {length},{angle})?")
        raise InputError(f"{where(r)}: {who} is {distance_m[r]:.1f} m from the world origin, more than "
                         f"{MAX_REACH_M:g} m: {fix} (poses in a world frame that far from the robot are not "
                         "supported: give them in the robot base frame)", source=source)


def _check_euler(euler: str) -> str:
    ok = len(euler) == 3 and (set(euler) <= set("xyz") or set(euler) <= set("XYZ")) and \
        euler[0] != euler[1] and euler[1] != euler[2]
    if not ok:
        raise InputError(f"--euler must be three axes, all lower case (fixed axes) or all upper case (moving axes), "
                         f"no axis twice in a row (e.g. xyz, ZYX, ZYZ), got {euler!r}")
    return euler


def _read_tum(path: Path, images: list[str], *, max_dt_s: float, scale_m: float,
              time_offset_s: float = 0.0) -> PoseTable:
    from .se3 import interpolate_transforms, transform_from_tum_row

    if not path.is_file():
        raise InputError("file not found", source=path)
    t, poses, lines = [], [], []
    t_ref_s = None          # whole seconds of the first row, subtracted in decimal (Unix times)
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise InputError(f"line {lineno}: {len(fields)} fields, a TUM row has 8 (t x y z qx qy qz qw)", source=path)
        try:
            v = np.array([float(x) for x in fields])
        except ValueError:
            raise InputError(f"line {lineno}: not all numbers ({line[:60]!r})", source=path) from None
        if not np.isfinite(v).all():
            raise InputError(f"line {lineno}: NaN or infinite value", source=path)
        _check_quaternion(v[4:8], path=path, line=lineno, column="qx..qw")
        if t_ref_s is None:
            t_ref_s = reference_time_s([fields[0]])
        v[0] = relative_time_s(fields[0], t_ref_s)
        if t and v[0] <= t[-1]:
            raise InputError(f"line {lineno}: time {fields[0]} s does not increase (previous "
                             f"{absolute_time_text(t[-1], t_ref_s, digits=6)} s)", source=path)
        t.append(v[0])
        poses.append(transform_from_tum_row(np.r_[v[1:4] * scale_m, v[4:8]]))
        lines.append(lineno)
    if not t:
        raise InputError("has no pose rows", source=path)
    t_s = np.array(t)
    names, T_list, rows = [], [], []
    for name in sorted(images):
        try:
            ti_cam = relative_time_s(Path(name).stem, t_ref_s)
        except (InvalidOperation, ValueError, OverflowError):
            ti_cam = float("nan")
        if not np.isfinite(ti_cam):
            raise InputError(f"image '{name}' is not named by its timestamp in seconds (e.g. 1305031102.175304.png), "
                             "which --pose-format tum needs to match it to a pose", source=path) from None
        ti = ti_cam - time_offset_s         # the image's time in the robot's clock
        k = int(np.argmin(np.abs(t_s - ti)))
        if abs(t_s[k] - ti) > max_dt_s:
            shifted = f", {absolute_time_text(ti, t_ref_s, digits=6)} s in the robot's clock" if time_offset_s else ""
            raise InputError(f"image '{name}' (t = {absolute_time_text(ti_cam, t_ref_s, digits=6)} s{shifted}) has no "
                             f"pose within {max_dt_s:g} s (nearest: line {lines[k]}, t = "
                             f"{absolute_time_text(t_s[k], t_ref_s, digits=6)} s)", source=path)
        names.append(name)
        # interpolated at the image time (clamped to the track: the nearest sample is within max_dt_s)
        tq = np.clip(np.array([ti]), t_s[0], t_s[-1])
        T_list.append(interpolate_transforms(tq, t_s, np.stack(poses))[0] if len(t_s) > 1 else poses[0])
        rows.append(lines[k])
    return PoseTable(names, np.stack(T_list), np.array(rows))


def _check_quaternion(q: np.ndarray, *, path: Path | None, line: int, column: str, row_word: str = "line") -> None:
    n = float(np.linalg.norm(q))
    if abs(n - 1) > 1e-2:
        raise InputError(f"{row_word} {line}, columns {column}: quaternion norm is {n:.4g}, not 1 (is the order "
                         "x y z w, in these columns?)", source=path)


def read_pose_table(path: str | Path, *, fmt: PoseFormat = "xyzq", euler: str = "xyz",
                    units: tuple[str, str] | str | None = None, images: list[str] | None = None,
                    max_dt_s: float = 0.05, time_offset_s: float = 0.0,
                    format_flag: str = "--pose-format") -> PoseTable:
    """Read a hand-eye pose log: ``T_world_link`` per image.

    Args:
        path: the log file.
        fmt: its layout, one of ``POSE_FORMATS``.
        euler: axis order of the angles for ``xyzeuler`` (scipy's convention: lower case fixed
            axes, upper case moving axes).
        units: (length unit of the translations: m | mm, angle unit: deg | rad) as a pair or
            ``"mm,deg"``; angles are used by ``xyzeuler`` and ``xyzrotvec`` only. Default: metres,
            radians for ``xyzrotvec``; ``xyzeuler`` needs them (``pose_units``).
        images: image file names to match by timestamp (``tum`` only).
        max_dt_s: largest time between an image and its nearest pose sample (``tum`` only).
        time_offset_s: camera clock minus robot clock (``tum`` only): an image named ``t`` gets the
            pose logged at ``t - time_offset_s``.
        format_flag: the flag that chose ``fmt``, for messages.

    Returns:
        The table; rotations are projected onto SO(3) after a 1e-3 check.

    Raises:
        InputError: missing file or column, wrong field count, a value that is not a number, a
            quaternion that is not unit, a matrix that is not a rigid transform (with a hint when it
            looks transposed), an image without a pose, numbers that belie the units
            (``MAX_REACH_M``, ``MAX_ANGLE_RAD``), xyzeuler without units.
    """
    path = Path(path)
    if fmt not in POSE_FORMATS:
        raise InputError(f"unknown pose format {fmt!r} (known: {', '.join(POSE_FORMATS)})")
    length, angle = pose_units(fmt, units, format_flag=format_flag)
    if fmt == "tum":
        table = _read_tum(path, list(images or []), max_dt_s=max_dt_s, scale_m=TRANSLATION_UNITS[length],
                          time_offset_s=time_offset_s)
        # the poses at the images (interpolated): mm read as m lands them hundreds of metres out
        _check_pose_units(np.zeros((len(table.images), 8)), table.T_world_link, fmt=fmt, units=(length, angle),
                          where=lambda r: f"the pose at image {table.images[r]} (line {table.rows[r]})", link=None,
                          source=path)
        return table
    header, body = _read_csv(path)
    if "image" not in header:
        raise InputError(f"missing column image (header has: {', '.join(header)})", source=path)
    if fmt == "xyzq":
        numeric = ["x", "y", "z", "qx", "qy", "qz", "qw"]
        missing = [c for c in numeric if c not in header]
        if missing:
            raise InputError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} (header has: "
                             f"{', '.join(header)}; --pose-format xyzq wants image,x,y,z,qx,qy,qz,qw)", source=path)
    else:
        numeric = [h for h in header if h != "image"]
        if len(numeric) != POSE_COLUMNS[fmt]:
            raise InputError(f"--pose-format {fmt} wants the column image plus {POSE_COLUMNS[fmt]} numbers, the header "
                             f"has {len(numeric)} others ({', '.join(numeric)})", source=path)
        if fmt == "xyzeuler":
            _check_euler(euler)
    values, text = _columns(path, header, body, numeric, ("image",))
    rows = np.array([lineno for lineno, _ in body])
    T = poses_from_values(values, fmt=fmt, euler=euler, units=units, path=path, lines=rows, format_flag=format_flag)
    return PoseTable(text["image"], T, rows, values)


def poses_from_values(values: np.ndarray, *, fmt: PoseFormat, euler: str = "xyz",
                      units: tuple[str, str] | str | None = None, path: str | Path | None = None,
                      lines: np.ndarray | None = None, row_word: str = "line", column: str | None = None,
                      link: str | None = None, format_flag: str = "--pose-format") -> np.ndarray:
    """``T_world_link`` from rows of numbers laid out as a pose format (the parsing behind
    ``read_pose_table``, shared with pose-valued robot states such as a LeRobot
    ``observation.state`` holding x, y, z, qx, qy, qz, qw).

    Args:
        values: (N, k) numbers in the column order of ``fmt`` (k = 7 for ``xyzq``, 16 for the
            matrices, 6 for ``xyzeuler`` / ``xyzrotvec``); ``tum`` is a file layout, not a row one.
        fmt: the layout (``POSE_FORMATS`` without ``tum``).
        euler, units: as for ``read_pose_table``.
        path, lines, row_word: for messages: the file and each row's number (default 1..N),
            named ``row_word`` (``line`` in a CSV, ``frame`` in a recording).
        column, link, format_flag: for messages: the column holding the rows, the link whose pose
            they are, the flag that chose ``fmt``.

    Returns:
        (N, 4, 4) float64, rotations checked and projected onto SO(3).

    Raises:
        InputError: a row that is not a pose; numbers that belie the units (a position beyond
            ``MAX_REACH_M``: mm read as m; radians beyond a turn: degrees read as radians).
    """
    from scipy.spatial.transform import Rotation

    from .se3 import make_transform, matrix_from_qxyzw

    values = np.asarray(values, dtype=np.float64)
    width = {"xyzq": 7, **POSE_COLUMNS}.get(fmt)
    if width is None:
        raise InputError(f"pose format {fmt!r} is not a row layout (row layouts: xyzq, {', '.join(POSE_COLUMNS)})")
    if values.ndim != 2 or values.shape[1] != width:
        raise InputError(f"pose format {fmt} wants {width} numbers per row, got shape {values.shape}", source=path)
    if not np.all(np.isfinite(values)):
        r = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise InputError(f"{row_word} {r if lines is None else int(lines[r])}: NaN or infinite value", source=path)
    if fmt == "xyzeuler":
        _check_euler(euler)
    names = pose_units(fmt, units, format_flag=format_flag)
    scale_m, scale_rad = TRANSLATION_UNITS[names[0]], ANGLE_UNITS[names[1]]
    path = None if path is None else Path(path)
    T = np.empty((len(values), 4, 4))
    for r, v in enumerate(values):
        line = r if lines is None else int(lines[r])
        if fmt == "xyzq":
            _check_quaternion(v[3:7], path=path, line=line, column="qx,qy,qz,qw", row_word=row_word)
            T[r] = make_transform(matrix_from_qxyzw(v[3:7]), v[:3] * scale_m)
        elif fmt in ("matrix4x4", "libfranka"):
            M = v.reshape(4, 4) if fmt == "matrix4x4" else v.reshape(4, 4).T
            M = _rotation_from_matrix(M, path=path, line=line, fmt=fmt, row_word=row_word)
            M[:3, 3] *= scale_m
            T[r] = M
        elif fmt == "xyzeuler":
            T[r] = make_transform(Rotation.from_euler(euler, v[3:6] * scale_rad).as_matrix(), v[:3] * scale_m)
        else:
            T[r] = make_transform(Rotation.from_rotvec(v[3:6] * scale_rad).as_matrix(), v[:3] * scale_m)
    where = lambda r: (f"{row_word} {r if lines is None else int(lines[r])}"  # noqa: E731
                       + (f", column {column}" if column else ""))
    _check_pose_units(values, T, fmt=fmt, units=names, where=where, link=link, source=path)
    return T
