"""Robot logs: joint-position CSVs (CONTRACT.md "Robot logs").

A joint log is a CSV with a header, a column ``t`` (seconds) and one column per joint named as in
the URDF; other columns are ignored. Hand-eye capture files share the reader, with a text column
``image`` instead of (or besides) ``t``. Every problem names the file, the row and the column.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .robot import JOINT_LIMIT_TOL


@dataclass(frozen=True, eq=False)
class JointTable:
    """Rows of a joint CSV.

    Attributes:
        joint_names: (n,) the joint columns read, in the order asked for.
        q: (N, n) joint positions, float64.
        t_s: (N,) timestamps in seconds, or None when the table has no time column.
        text: text columns asked for, each a list of N strings.
        rows: (N,) 1-based line numbers in the file (the header is line 1), for messages.
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    t_s: np.ndarray | None
    text: dict[str, list[str]]
    rows: np.ndarray

    def __len__(self) -> int:
        return len(self.q)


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
    if not path.is_file():
        raise InputError("file not found", source=path)
    try:
        with open(path, newline="") as f:
            lines = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"not a readable CSV file ({exc})", source=path) from None
    lines = [(i, row) for i, row in enumerate(lines, start=1) if any(c.strip() for c in row)]
    if not lines:
        raise InputError("is empty; expected a header line and one row per sample", source=path)
    header_line, header = lines[0]
    header = [h.strip() for h in header]
    numeric = ([time_column] if time_column else []) + list(joint_names)
    missing = [c for c in numeric + list(text_columns) if c not in header]
    if missing:
        raise InputError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"(header has: {', '.join(header)})", source=path)
    col = {name: header.index(name) for name in numeric + list(text_columns)}
    body = lines[1:]
    if not body:
        raise InputError("has a header but no rows", source=path)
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
    rows = np.array([lineno for lineno, _ in body])
    t_s = None
    q = values
    if time_column:
        t_s, q = values[:, 0], values[:, 1:]
        bad = np.nonzero(np.diff(t_s) <= 0)[0]
        if len(bad):
            i = bad[0] + 1
            raise InputError(f"line {rows[i]}, column {time_column}: time {t_s[i]:g} s does not increase "
                             f"(previous row has {t_s[i - 1]:g} s)", source=path)
    if limits is not None:
        limits = np.asarray(limits, dtype=np.float64)
        lo = q < limits[:, 0] - JOINT_LIMIT_TOL
        hi = q > limits[:, 1] + JOINT_LIMIT_TOL
        if np.any(lo | hi):
            r, k = np.argwhere(lo | hi)[0]
            raise InputError(f"line {rows[r]}, column {joint_names[k]}: {q[r, k]:g} is outside the joint "
                             f"limits [{limits[k, 0]:g}, {limits[k, 1]:g}] (joint positions are in radians)",
                             source=path)
    return JointTable(tuple(joint_names), q, t_s, text, rows)
