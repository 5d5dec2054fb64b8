"""Calibration targets in Kalibr's YAML format, plus ChArUco (CONTRACT.md "Calibration target").

Each target knows its corner points (ids and positions in the board frame, metres, z = 0) and
how it looks (``intensity(xy_board)``: 0 black, 1 white, exact at every point, used by the
renderer). Board frames:

- ``checkerboard``: origin at the first inner corner, x along ``targetCols``, y along
  ``targetRows``; point id ``r * cols + c`` at ``(c * colSpacing, r * rowSpacing)``. The outer
  square diagonal from corner 0 is black.
- ``aprilgrid`` (Kalibr): x right, y UP as printed, origin at the lower-left outer corner of tag 0;
  tag t at row ``t // tagCols`` (row 0 at the bottom), column ``t % tagCols``; 36h11 tags with a
  2-bit black border, ``tagSize`` the outer edge of the black square, gaps of
  ``tagSpacing * tagSize`` with small black squares at the crossings; the four corners of tag t
  (lower-left, lower-right, upper-right, upper-left) are points ``base, base+1, base+2C+1, base+2C``
  with ``base = (t // C) * 4C + (t % C) * 2`` and C = tagCols.
- ``charuco`` (OpenCV >= 4.6 layout, or the legacy one): OpenCV's board frame, x right, y down as
  printed, origin at the top-left corner of the board; point id = OpenCV's ChArUco corner id.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np
import yaml

from rigtools.errors import InputError
from rigtools.io import load_yaml


@dataclass(frozen=True)
class Checkerboard:
    cols: int                 # inner corners along x
    rows: int                 # inner corners along y
    col_spacing_m: float
    row_spacing_m: float
    kind: str = "checkerboard"

    @property
    def n_points(self) -> int:
        return self.cols * self.rows

    def object_points(self) -> np.ndarray:
        """(M, 3) board-frame corner positions, indexed by point id."""
        r, c = np.divmod(np.arange(self.n_points), self.cols)
        return np.stack([c * self.col_spacing_m, r * self.row_spacing_m, np.zeros(self.n_points)], axis=-1)

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the printed pattern (squares only)."""
        return (-self.col_spacing_m, self.cols * self.col_spacing_m, -self.row_spacing_m,
                self.rows * self.row_spacing_m)

    def intensity(self, xy: np.ndarray) -> np.ndarray:
        ci = np.floor(xy[..., 0] / self.col_spacing_m)
        ri = np.floor(xy[..., 1] / self.row_spacing_m)
        return ((ci + ri) % 2 != 0).astype(np.float64)  # square (-1, -1) is black

    @property
    def symmetric(self) -> bool:
        """True when a 180-degree turn of the board maps the pattern onto itself (cols+rows even)."""
        return (self.cols + self.rows) % 2 == 0


@dataclass(frozen=True)
class AprilGrid:
    tag_cols: int
    tag_rows: int
    tag_size_m: float
    tag_spacing: float        # gap / tag_size
    kind: str = "aprilgrid"
    border_bits: int = 2

    @property
    def n_points(self) -> int:
        return 4 * self.tag_cols * self.tag_rows

    @property
    def pitch_m(self) -> float:
        return (1.0 + self.tag_spacing) * self.tag_size_m

    def corner_ids(self, tag_id: np.ndarray) -> np.ndarray:
        """(..., 4) point ids of (lower-left, lower-right, upper-right, upper-left) of each tag."""
        t = np.asarray(tag_id)
        C = self.tag_cols
        base = (t // C) * 4 * C + (t % C) * 2
        return np.stack([base, base + 1, base + 2 * C + 1, base + 2 * C], axis=-1)

    def object_points(self) -> np.ndarray:
        """(M, 3) board-frame corner positions, indexed by Kalibr's point id."""
        pr, pc = np.divmod(np.arange(self.n_points), 2 * self.tag_cols)
        x = (pc // 2) * self.pitch_m + (pc % 2) * self.tag_size_m
        y = (pr // 2) * self.pitch_m + (pr % 2) * self.tag_size_m
        return np.stack([x, y, np.zeros_like(x)], axis=-1)

    def extent(self) -> tuple[float, float, float, float]:
        g = self.tag_spacing * self.tag_size_m
        return (-g, self.tag_cols * self.pitch_m, -g, self.tag_rows * self.pitch_m)

    def tag_bits(self) -> np.ndarray:
        """(n_tags, B, B) 1 = white, 0 = black, row 0 at the TOP of the printed tag.

        Kalibr prints each 36h11 code rotated by 180 degrees relative to OpenCV's
        ``generateImageMarker`` (kalibr_create_target_pdf: ``np.rot90(code, 2)``); checked
        bit by bit against Kalibr's code table in the tests.
        """
        import cv2
        d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        n = 6 + 2 * self.border_bits
        return np.stack([np.rot90(cv2.aruco.generateImageMarker(d, t, n, borderBits=self.border_bits) > 127, 2)
                         for t in range(self.tag_cols * self.tag_rows)]).astype(np.float64)

    def intensity(self, xy: np.ndarray) -> np.ndarray:
        bits = _cached_bits(self)
        n = bits.shape[1]
        x, y = xy[..., 0], xy[..., 1]
        c, u = np.divmod(x, self.pitch_m)
        r, v = np.divmod(y, self.pitch_m)
        in_tag_x, in_tag_y = u < self.tag_size_m, v < self.tag_size_m
        valid_tag = (c >= 0) & (c < self.tag_cols) & (r >= 0) & (r < self.tag_rows)
        out = np.ones(x.shape)
        # gap crossings: small black squares
        out[~in_tag_x & ~in_tag_y] = 0.0
        m = in_tag_x & in_tag_y & valid_tag
        t = (r[m] * self.tag_cols + c[m]).astype(int)
        bx = np.clip((u[m] / self.tag_size_m * n).astype(int), 0, n - 1)
        by = np.clip(((self.tag_size_m - v[m]) / self.tag_size_m * n).astype(int), 0, n - 1)  # y up
        out[m] = bits[t, by, bx]
        return out


@dataclass(frozen=True)
class Charuco:
    squares_x: int
    squares_y: int
    square_size_m: float
    marker_size_m: float
    dictionary: str
    legacy: bool = False
    kind: str = "charuco"

    def board(self):
        import cv2
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        b = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_size_m, self.marker_size_m, d)
        b.setLegacyPattern(self.legacy)
        return b

    @property
    def n_points(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def object_points(self) -> np.ndarray:
        return np.asarray(self.board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def extent(self) -> tuple[float, float, float, float]:
        return (0.0, self.squares_x * self.square_size_m, 0.0, self.squares_y * self.square_size_m)

    def intensity(self, xy: np.ndarray) -> np.ndarray:
        squares, marker_bits, marker_at = _cached_charuco(self)
        x, y = xy[..., 0], xy[..., 1]
        s = self.square_size_m
        i = np.floor(x / s).astype(int)
        j = np.floor(y / s).astype(int)
        inside = (i >= 0) & (i < self.squares_x) & (j >= 0) & (j < self.squares_y)
        out = np.ones(x.shape)
        ii, jj = np.clip(i, 0, self.squares_x - 1), np.clip(j, 0, self.squares_y - 1)
        out[inside] = squares[jj[inside], ii[inside]]
        # markers inside white squares
        k = marker_at[jj, ii]
        m = inside & (k >= 0)
        margin = 0.5 * (s - self.marker_size_m)
        u = x[m] - ii[m] * s - margin
        v = y[m] - jj[m] * s - margin
        nb = marker_bits.shape[1]
        in_marker = (u >= 0) & (u < self.marker_size_m) & (v >= 0) & (v < self.marker_size_m)
        bx = np.clip((u / self.marker_size_m * nb).astype(int), 0, nb - 1)
        by = np.clip((v / self.marker_size_m * nb).astype(int), 0, nb - 1)  # y down
        vals = out[m]
        vals[in_marker] = marker_bits[k[m][in_marker], by[in_marker], bx[in_marker]]
        out[m] = vals
        return out


Target = Union[Checkerboard, AprilGrid, Charuco]

_BITS_CACHE: dict = {}


def _cached_bits(t: AprilGrid) -> np.ndarray:
    if t not in _BITS_CACHE:
        _BITS_CACHE[t] = t.tag_bits()
    return _BITS_CACHE[t]


def _cached_charuco(t: Charuco):
    if t not in _BITS_CACHE:
        import cv2
        b = t.board()
        d = b.getDictionary()
        s = t.square_size_m
        squares = np.zeros((t.squares_y, t.squares_x))      # 0 black, 1 white
        marker_at = -np.ones((t.squares_y, t.squares_x), dtype=int)
        ids = np.asarray(b.getIds()).reshape(-1)
        bits = []
        for k, (mid, corners) in enumerate(zip(ids, b.getObjPoints())):
            centre = np.asarray(corners)[:, :2].mean(0)
            i, j = int(centre[0] // s), int(centre[1] // s)
            squares[j, i] = 1.0
            marker_at[j, i] = k
            nb = d.markerSize + 2
            bits.append(cv2.aruco.generateImageMarker(d, int(mid), nb, borderBits=1) > 127)
        _BITS_CACHE[t] = (squares, np.asarray(bits, dtype=np.float64), marker_at)
    return _BITS_CACHE[t]


# ---- YAML ------------------------------------------------------------------------------------

def _num(data: dict, key: str, path, *, integer: bool = False, positive: bool = True):
    if key not in data:
        raise InputError("is missing", source=path, key=key)
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise InputError(f"must be a number, got {v!r}", source=path, key=key)
    if integer and not float(v).is_integer():
        raise InputError(f"must be an integer, got {v!r}", source=path, key=key)
    if positive and v <= 0:
        raise InputError(f"must be positive, got {v!r}", source=path, key=key)
    return int(v) if integer else float(v)


def target_from_dict(data, *, source: str | Path | None = None) -> Target:
    """Parse a Kalibr-style target mapping (plus ChArUco)."""
    path = source
    if not isinstance(data, dict) or "target_type" not in data:
        raise InputError("a target file needs 'target_type' (checkerboard | aprilgrid | charuco)", source=path)
    kind = str(data["target_type"])
    if kind == "checkerboard":
        t = Checkerboard(cols=_num(data, "targetCols", path, integer=True),
                         rows=_num(data, "targetRows", path, integer=True),
                         col_spacing_m=_num(data, "colSpacingMeters", path),
                         row_spacing_m=_num(data, "rowSpacingMeters", path))
        if t.cols < 2 or t.rows < 2:
            raise InputError("a checkerboard needs at least 2 x 2 inner corners", source=path, key="targetCols")
        return t
    if kind == "aprilgrid":
        t = AprilGrid(tag_cols=_num(data, "tagCols", path, integer=True), tag_rows=_num(data, "tagRows", path, integer=True),
                      tag_size_m=_num(data, "tagSize", path), tag_spacing=_num(data, "tagSpacing", path))
        if t.tag_cols * t.tag_rows > 587:
            raise InputError("36h11 has 587 tags; the grid asks for more", source=path, key="tagCols")
        return t
    if kind == "charuco":
        import cv2
        dictionary = str(data.get("dictionary", ""))
        if not dictionary.startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
            raise InputError(f"unknown OpenCV dictionary {dictionary!r} (e.g. DICT_5X5_100)", source=path,
                             key="dictionary")
        legacy = data.get("legacyPattern", False)
        if not isinstance(legacy, bool):
            raise InputError(f"must be true or false, got {legacy!r}", source=path, key="legacyPattern")
        t = Charuco(squares_x=_num(data, "squaresX", path, integer=True),
                    squares_y=_num(data, "squaresY", path, integer=True),
                    square_size_m=_num(data, "squareSize", path), marker_size_m=_num(data, "markerSize", path),
                    dictionary=dictionary, legacy=legacy)
        if t.marker_size_m >= t.square_size_m:
            raise InputError("markerSize must be smaller than squareSize", source=path, key="markerSize")
        if t.squares_x < 2 or t.squares_y < 2:
            raise InputError("a ChArUco board needs at least 2 x 2 squares", source=path, key="squaresX")
        n_markers = (t.squares_x * t.squares_y) // 2
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
        if n_markers > d.bytesList.shape[0]:
            raise InputError(f"the board needs {n_markers} markers, {dictionary} has {d.bytesList.shape[0]}",
                             source=path, key="dictionary")
        return t
    raise InputError(f"unknown target_type {kind!r} (checkerboard | aprilgrid | charuco)", source=path,
                     key="target_type")


def load_target(path: str | Path) -> Target:
    """Read a target YAML file (Kalibr's keys, plus ChArUco)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("target file not found", source=path)
    try:
        data = load_yaml(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"invalid YAML: {str(exc).splitlines()[0]}", source=path) from None
    return target_from_dict(data, source=path)


def target_to_dict(t: Target) -> dict:
    """The YAML mapping of a target (Kalibr's key names)."""
    if isinstance(t, Checkerboard):
        return {"target_type": "checkerboard", "targetCols": t.cols, "targetRows": t.rows,
                "rowSpacingMeters": t.row_spacing_m, "colSpacingMeters": t.col_spacing_m}
    if isinstance(t, AprilGrid):
        return {"target_type": "aprilgrid", "tagCols": t.tag_cols, "tagRows": t.tag_rows, "tagSize": t.tag_size_m,
                "tagSpacing": t.tag_spacing}
    return {"target_type": "charuco", "squaresX": t.squares_x, "squaresY": t.squares_y,
            "squareSize": t.square_size_m, "markerSize": t.marker_size_m, "dictionary": t.dictionary,
            "legacyPattern": t.legacy}
