"""Target detectors with known pixel conventions and corner order.

Every detector returns a ``Detection``: point ids (as defined in ``calib.targets``) and their
pixel positions in OpenCV's convention (centre of the top-left pixel at (0, 0)), or a
``NotFound`` carrying the reason. Nothing is dropped silently.

- checkerboard: ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` (not the SB detector by
  default: it is biased under blur). The 180-degree ambiguity is resolved from the colour of the
  outer square at corner 0 where the board allows it (cols + rows odd).
- charuco: ``cv2.aruco.CharucoDetector`` (partial views, legacy pattern as the target says).
- aprilgrid: the ``aprilgrid`` package (Kalibr's detector in Python; it reports Kalibr's corner
  order). OpenCV's aruco was measured on Kalibr-layout renders and rejected: the crossing squares
  merge with the tag contours, so it finds 60-80 % of the tags, none below ~25 px, with corners
  2-3 px inside the true ones. Corners within ``border_px`` of the image edge are dropped.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Union

import cv2
import numpy as np

from .targets import AprilGrid, Charuco, Checkerboard, Target

MIN_POINTS = 6


@dataclass(frozen=True, eq=False)
class Detection:
    """Corners found in one image.

    Attributes:
        ids: (M,) point ids.
        uv: (M, 2) float64 pixel positions.
        width, height: image size in pixels.
        orientation_known: False when a symmetric checkerboard leaves a 180-degree ambiguity
            (harmless for intrinsics, not for hand-eye).
    """

    ids: np.ndarray
    uv: np.ndarray
    width: int
    height: int
    orientation_known: bool = True

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class NotFound:
    reason: str


DetectResult = Union[Detection, NotFound]


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def detect(target: Target, image: np.ndarray, *, border_px: float = 4.0) -> DetectResult:
    """Detect ``target`` in an image (grey or BGR uint8)."""
    gray = _gray(np.ascontiguousarray(image))
    if isinstance(target, Checkerboard):
        return detect_checkerboard(target, gray)
    if isinstance(target, Charuco):
        return detect_charuco(target, gray)
    return detect_aprilgrid(target, gray, border_px=border_px)


def _corner_spacing_px(uv: np.ndarray) -> float:
    """Median distance from each corner to its nearest neighbour, in pixels."""
    if len(uv) < 2:
        return 9.0
    d = np.linalg.norm(uv[:, None] - uv[None], axis=-1)
    d[d == 0] = np.inf
    return float(np.median(d.min(axis=1)))


def _subpix_window(uv: np.ndarray) -> int:
    """Half window for cornerSubPix: about a third of the corner spacing, 2..11 px."""
    return int(np.clip(round(_corner_spacing_px(uv) / 3.0), 2, 11))


_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


def detect_checkerboard(target: Checkerboard, gray: np.ndarray) -> DetectResult:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (target.cols, target.rows), flags=flags)
    if not found:
        return NotFound(f"no {target.cols}x{target.rows} checkerboard found")
    uv = corners.reshape(-1, 2).astype(np.float64)
    w = _subpix_window(uv)
    uv = cv2.cornerSubPix(gray, uv.astype(np.float32).reshape(-1, 1, 2), (w, w), (-1, -1), _SUBPIX)
    uv = uv.reshape(-1, 2).astype(np.float64)
    C = target.cols
    # OpenCV may return the grid mirrored (rows in reverse): the board frame has x right, y down
    # as seen from the camera, so (x axis) x (y axis) must be positive in image coordinates
    grid = uv.reshape(target.rows, C, 2)
    ax, ay = grid[0, -1] - grid[0, 0], grid[-1, 0] - grid[0, 0]
    if ax[0] * ay[1] - ax[1] * ay[0] < 0:
        uv = grid[::-1].reshape(-1, 2).copy()
    # corner 0's outer square is black on our boards; OpenCV may start from the opposite corner
    outer = uv[0] + 0.5 * (uv[0] - uv[1]) + 0.5 * (uv[0] - uv[C])
    beside = uv[0] + 0.5 * (uv[0] - uv[1]) + 0.5 * (uv[C] - uv[0])   # square (-1, 0): opposite colour
    blurred = cv2.GaussianBlur(gray, (0, 0), 1.0)

    def level(p):
        x, y = int(round(p[0])), int(round(p[1]))
        if 0 <= x < gray.shape[1] and 0 <= y < gray.shape[0]:
            return float(blurred[y, x])
        return None

    lo, li = level(outer), level(beside)
    if not target.symmetric and lo is not None and li is not None and lo > li:
        uv = uv[::-1].copy()
    return Detection(np.arange(target.n_points), uv, gray.shape[1], gray.shape[0],
                     orientation_known=not target.symmetric)


def detect_charuco(target: Charuco, gray: np.ndarray) -> DetectResult:
    board = target.board()
    params = cv2.aruco.CharucoParameters()
    params.tryRefineMarkers = True
    dparams = cv2.aruco.DetectorParameters()
    dparams.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.CharucoDetector(board, params, dparams)
    corners, ids, marker_corners, marker_ids = detector.detectBoard(gray)
    if marker_ids is None or len(marker_ids) == 0:
        return NotFound(f"no {target.dictionary} markers found")
    if ids is None or len(ids) < MIN_POINTS:
        n = 0 if ids is None else len(ids)
        hint = "" if n else " (markers found but no corners: check legacyPattern and the dictionary)"
        return NotFound(f"only {n} ChArUco corners found, need {MIN_POINTS}{hint}")
    uv = corners.reshape(-1, 2).astype(np.float64)
    # CharucoDetector's interpolated corners sit ~0.5 px off on exact renders: re-locate each
    # on its chessboard X-junction
    # the window must stay inside the white margin between a corner and the markers
    margin = 0.5 * (target.square_size_m - target.marker_size_m) / target.square_size_m
    # per corner: a tilted board is foreshortened on one side, so one window for the whole board
    # would reach the markers there
    d = np.linalg.norm(uv[:, None] - uv[None], axis=-1)
    d[d == 0] = np.inf
    local = d.min(axis=1)                                              # nearest corner, px
    wins = np.clip(np.round(local * margin * 0.9), 2, 11).astype(int)
    refined = uv.copy()
    for w in np.unique(wins):
        sel = wins == w
        refined[sel] = cv2.cornerSubPix(gray, uv[sel].astype(np.float32).reshape(-1, 1, 2), (int(w), int(w)),
                                        (-1, -1), _SUBPIX).reshape(-1, 2)
    uv = refined
    return Detection(ids.reshape(-1).astype(int), uv.reshape(-1, 2).astype(np.float64), gray.shape[1], gray.shape[0])


def detect_aprilgrid(target: AprilGrid, gray: np.ndarray, *, border_px: float = 4.0) -> DetectResult:
    detections = _aprilgrid_detector().detect(gray)
    if not detections:
        return NotFound("no 36h11 tags found")
    n_tags = target.tag_cols * target.tag_rows
    keep = [d for d in detections if d.tag_id < n_tags]
    if not keep:
        return NotFound(f"36h11 tags found, but none with an id below {n_tags} (another grid?)")
    # the detector reports Kalibr's corner order (lower-left, lower-right, upper-right, upper-left)
    uv = np.stack([np.asarray(d.corners, dtype=np.float64).reshape(4, 2) for d in keep]).reshape(-1, 2)
    pids = target.corner_ids(np.array([d.tag_id for d in keep])).reshape(-1)
    h, w = gray.shape
    inside = (uv[:, 0] >= border_px) & (uv[:, 0] <= w - 1 - border_px) & (uv[:, 1] >= border_px) \
        & (uv[:, 1] <= h - 1 - border_px)
    if inside.sum() < MIN_POINTS:
        return NotFound(f"only {int(inside.sum())} AprilGrid corners away from the image border, need {MIN_POINTS}")
    order = np.argsort(pids[inside], kind="stable")
    return Detection(pids[inside][order], uv[inside][order], w, h)


@functools.lru_cache(maxsize=1)
def _aprilgrid_detector():
    from aprilgrid import Detector
    return Detector("t36h11")
