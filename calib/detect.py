"""Target detectors with known pixel conventions and corner order.

Every detector returns a ``Detection``: point ids (as defined in ``calib.targets``) and their
pixel positions in OpenCV's convention (centre of the top-left pixel at (0, 0)), or a
``NotFound`` carrying the reason. Nothing is dropped silently.

- checkerboard: ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` first (on the half-size
  image first when the image is large, then full size, then with quad filtering); only when
  all of those fail, the sector-based ``cv2.findChessboardCornersSB`` (normal, then exhaustive),
  whose corners are refined by the same ``cornerSubPix`` (its own are biased under blur). The
  detection records which method found it; a miss lists every method tried and what is visibly
  wrong with the image (contrast, exposure, blur). The 180-degree ambiguity is resolved from the
  colour of the outer square at corner 0 where the board allows it (cols + rows odd).
- charuco: ``cv2.aruco.CharucoDetector`` (partial views, legacy pattern as the target says).
- aprilgrid: the ``aprilgrid`` package (Kalibr's detector in Python; it reports Kalibr's corner
  order). OpenCV's aruco was measured on Kalibr-layout renders and rejected: the crossing squares
  merge with the tag contours, so it finds 60-80 % of the tags, none below ~25 px, with corners
  2-3 px inside the true ones. Corners within ``border_px`` of the image edge are dropped.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal, Union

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
        method: which detector found it (checkerboards: ``CheckerboardMethod``; ``charuco``,
            ``aprilgrid``).
    """

    ids: np.ndarray
    uv: np.ndarray
    width: int
    height: int
    orientation_known: bool = True
    method: str = ""

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class NotFound:
    """No usable detection in an image.

    Attributes:
        reason: what was missing, for the user.
        markers: ChArUco markers found nonetheless (too few corners interpolated from them: the
            signature of a target file with the other ``legacyPattern``, ``calib.pipeline``).
    """

    reason: str
    markers: int = 0


DetectResult = Union[Detection, NotFound]


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def detect(target: Target, image: np.ndarray, *, border_px: float = 4.0, prefer: str | None = None) -> DetectResult:
    """Detect ``target`` in an image (grey or BGR uint8).

    ``prefer``: a checkerboard method (``Detection.method`` of an earlier image of the same
    session) tried first; the others follow in their usual order.
    """
    gray = _gray(np.ascontiguousarray(image))
    if isinstance(target, Checkerboard):
        return detect_checkerboard(target, gray, prefer=prefer)
    if isinstance(target, Charuco):
        return detect_charuco(target, gray)
    return detect_aprilgrid(target, gray, border_px=border_px)


_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


CheckerboardMethod = Literal["classic", "classic-filter-quads", "classic-half", "sb", "sb-half", "sb-exhaustive"]
# findChessboardCorners is fast and, refined by cornerSubPix, unbiased; the sector-based detector
# (findChessboardCornersSB) finds boards the classic one misses (no white border, e.g. a board on
# a dark sheet; strong perspective), but its own corners are biased under blur, so its corners
# are refined by cornerSubPix as well. The classic one goes first; SB runs only when it fails
# (or first, when it found the previous image of the session: a failing classic search costs
# several times a successful SB one).
_CLASSIC = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_ATTEMPTS: tuple[tuple[str, str, int, bool], ...] = (
    # (method, detector, flags, on the half-size image)
    ("classic-half", "classic", _CLASSIC, True),
    ("classic", "classic", _CLASSIC, False),
    ("classic-filter-quads", "classic", _CLASSIC | cv2.CALIB_CB_FILTER_QUADS, False),
    ("sb-half", "sb", cv2.CALIB_CB_NORMALIZE_IMAGE, True),
    ("sb", "sb", cv2.CALIB_CB_NORMALIZE_IMAGE, False),
    ("sb-exhaustive", "sb", cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE, False),
)
SB_MAX_SHIFT_PX = 1.5          # see detect_checkerboard
HALF_SIZE_FROM_PX = 1280        # images whose longer side exceeds this are tried at half size first


def _find_checkerboard(target: Checkerboard, gray: np.ndarray, prefer: str | None = None
                       ) -> tuple[np.ndarray | None, str, list[str]]:
    """The first attempt of ``_ATTEMPTS`` (``prefer`` first) that finds the board: (M, 2)
    full-size pixels (before cornerSubPix), the method, and every method tried."""
    size = (target.cols, target.rows)
    big = max(gray.shape) > HALF_SIZE_FROM_PX
    half = None
    tried = []
    attempts = sorted(_ATTEMPTS, key=lambda a: a[0] != prefer)      # stable: the rest keep their order
    for method, kind, flags, on_half in attempts:
        if on_half and not big:
            continue
        if on_half and half is None:
            half = cv2.resize(gray, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        tried.append(method)
        uv = _attempt(kind, flags, half if on_half else gray, size, on_half)
        if uv is not None:
            return uv, method, tried
    return None, "", tried


def _attempt(kind: str, flags: int, img: np.ndarray, size: tuple[int, int], on_half: bool) -> np.ndarray | None:
    """One detector run: (cols x rows, 2) full-size pixels, or None."""
    if kind == "classic":
        found, corners = cv2.findChessboardCorners(img, size, flags=flags)
    else:
        found, corners = cv2.findChessboardCornersSB(img, size, flags=flags)
    if not found or corners is None or len(corners) != size[0] * size[1]:
        return None
    uv = corners.reshape(-1, 2).astype(np.float64)
    return 2.0 * uv + 0.5 if on_half else uv      # pixel centres: u_full = 2 (u_half + 0.5) - 0.5


def larger_checkerboard(target: Checkerboard, gray: np.ndarray, *, method: str) -> tuple[int, int] | None:
    """(cols, rows) of a board with one more column or row of inner corners than ``target``, found in
    ``gray`` by ``method`` (the attempt that found ``target`` there), or None. A checkerboard detector finds
    any part of a larger board, so a target file one corner short still calibrates, on a sub-board whose
    origin may shift by a square from image to image."""
    _, kind, flags, on_half = next(a for a in _ATTEMPTS if a[0] == method)
    img = cv2.resize(gray, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) if on_half else gray
    for size in ((target.cols + 1, target.rows), (target.cols, target.rows + 1)):
        if _attempt(kind, flags, img, size, on_half) is not None:
            return size
    return None


def _not_found_reason(target: Checkerboard, gray: np.ndarray, tried: list[str]) -> str:
    """Why no checkerboard was found: the methods tried and what is visibly wrong with the image."""
    hints = []
    lo, hi = np.percentile(gray, [1, 99])
    if hi - lo < 40:
        hints.append(f"low contrast (1-99 % grey levels {lo:.0f}-{hi:.0f})")
    dark, bright = float(np.mean(gray <= 5)), float(np.mean(gray >= 250))
    if bright > 0.25:
        hints.append(f"{100 * bright:.0f} % of the pixels saturated")
    if dark > 0.5:
        hints.append(f"{100 * dark:.0f} % of the pixels black")
    sharp = float(cv2.Laplacian(gray, cv2.CV_64F).var())
    if sharp < 20:
        hints.append(f"blurred (variance of the Laplacian {sharp:.1f})")
    hint = "; image " + ", ".join(hints) if hints else "; check targetCols/targetRows (inner corners) and that " \
        "the whole board is in the image"
    return f"no {target.cols}x{target.rows} checkerboard found (tried {', '.join(tried)}){hint}"


def _grid_spacing_px(uv: np.ndarray, cols: int, rows: int) -> float:
    """Median over corners of the distance to the nearest neighbour, in pixels (a corner's
    nearest neighbour on a board grid is one of its four grid neighbours)."""
    grid = uv.reshape(rows, cols, 2)
    near = np.full((rows, cols), np.inf)
    dx = np.linalg.norm(np.diff(grid, axis=1), axis=-1)        # (rows, cols - 1)
    dy = np.linalg.norm(np.diff(grid, axis=0), axis=-1)        # (rows - 1, cols)
    near[:, :-1] = np.minimum(near[:, :-1], dx)
    near[:, 1:] = np.minimum(near[:, 1:], dx)
    near[:-1] = np.minimum(near[:-1], dy)
    near[1:] = np.minimum(near[1:], dy)
    return float(np.median(near))


def _local_level(gray: np.ndarray, p: np.ndarray) -> float | None:
    """Grey level at ``p`` after a Gaussian blur of sigma 1 px (computed on a small patch)."""
    x, y = int(round(p[0])), int(round(p[1]))
    h, w = gray.shape
    if not (0 <= x < w and 0 <= y < h):
        return None
    r = 4
    x0, x1, y0, y1 = max(x - r, 0), min(x + r + 1, w), max(y - r, 0), min(y + r + 1, h)
    patch = cv2.GaussianBlur(gray[y0:y1, x0:x1], (0, 0), 1.0)
    return float(patch[y - y0, x - x0])


def detect_checkerboard(target: Checkerboard, gray: np.ndarray, *, prefer: str | None = None) -> DetectResult:
    """Checkerboard corners (see the module docstring); ``prefer`` is tried first (``detect``)."""
    uv, method, tried = _find_checkerboard(target, gray, prefer)
    if uv is None:
        return NotFound(_not_found_reason(target, gray, tried))
    C = target.cols
    w = int(np.clip(round(_grid_spacing_px(uv, C, target.rows) / 3.0), 2, 11))
    found_uv = uv
    uv = cv2.cornerSubPix(gray, uv.astype(np.float32).reshape(-1, 1, 2), (w, w), (-1, -1), _SUBPIX)
    uv = uv.reshape(-1, 2).astype(np.float64)
    # SB's own corners are sub-pixel already: a corner that cornerSubPix moves further than
    # SB_MAX_SHIFT_PX converged on something else (heavy blur, a neighbouring edge) and is dropped
    # (as Kalibr drops refined corners that move too far); the classic detector's quad corners
    # are coarser, so they are not judged this way
    trusted = np.ones(len(uv), bool)
    if method.startswith("sb"):
        trusted = np.linalg.norm(uv - found_uv, axis=1) <= SB_MAX_SHIFT_PX
    # OpenCV may return the grid mirrored (rows in reverse): the board frame has x right, y down
    # as seen from the camera, so (x axis) x (y axis) must be positive in image coordinates
    grid = uv.reshape(target.rows, C, 2)
    ax, ay = grid[0, -1] - grid[0, 0], grid[-1, 0] - grid[0, 0]
    if ax[0] * ay[1] - ax[1] * ay[0] < 0:
        uv = grid[::-1].reshape(-1, 2).copy()
        trusted = trusted.reshape(target.rows, C)[::-1].reshape(-1).copy()
    # corner 0's outer square is black on our boards; OpenCV may start from the opposite corner
    outer = uv[0] + 0.5 * (uv[0] - uv[1]) + 0.5 * (uv[0] - uv[C])
    beside = uv[0] + 0.5 * (uv[0] - uv[1]) + 0.5 * (uv[C] - uv[0])   # square (-1, 0): opposite colour
    lo, li = _local_level(gray, outer), _local_level(gray, beside)
    if not target.symmetric and lo is not None and li is not None and lo > li:
        uv = uv[::-1].copy()
        trusted = trusted[::-1].copy()
    # the sector-based detector also finds boards that run up to the image border; a corner whose
    # cornerSubPix window (half-width w, plus the gradient's pixel and a step of slack) does not fit
    # inside the image is biased (3-5x the error of the others on renders), so it is dropped
    ids = np.arange(target.n_points)
    h, wd = gray.shape
    keep = (uv[:, 0] >= w + 2) & (uv[:, 1] >= w + 2) & (uv[:, 0] <= wd - 1 - w - 2) & (uv[:, 1] <= h - 1 - w - 2)
    if keep.sum() < MIN_POINTS:
        return NotFound(f"the {target.cols}x{target.rows} checkerboard found ({method}) runs off the image: only "
                        f"{int(keep.sum())} corners away from the border, need {MIN_POINTS}")
    keep &= trusted
    if keep.sum() < MIN_POINTS:
        return NotFound(f"the {target.cols}x{target.rows} checkerboard found ({method}) cannot be refined: "
                        f"cornerSubPix moves {int((~trusted).sum())} of its corners by more than "
                        f"{SB_MAX_SHIFT_PX:g} px (blurred?)")
    return Detection(ids[keep], uv[keep], wd, h, orientation_known=not target.symmetric, method=method)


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
        return NotFound(f"only {n} ChArUco corners found, need {MIN_POINTS}{hint}", markers=len(marker_ids))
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
    return Detection(ids.reshape(-1).astype(int), uv.reshape(-1, 2).astype(np.float64), gray.shape[1], gray.shape[0],
                     method="charuco")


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
    return Detection(pids[inside][order], uv[inside][order], w, h, method="aprilgrid")


@functools.lru_cache(maxsize=1)
def _aprilgrid_detector():
    from aprilgrid import Detector
    return Detector("t36h11")
