"""Image folders to calibrations: reading, detecting with reasons, and the rig-file record."""

from __future__ import annotations

import datetime as _dt
from dataclasses import replace
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from rigtools.errors import InputError
from rigtools.io import read_image

from .detect import MIN_POINTS, Detection, NotFound, detect, larger_checkerboard
from .intrinsics import IntrinsicsConfig, IntrinsicsResult, calibrate_intrinsics, views_from_detections
from .targets import Target, target_to_dict

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}


def list_images(folder: str | Path) -> list[Path]:
    """Image files of a folder, sorted by name. Raises InputError for a missing or empty folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("image folder not found", source=folder)
    paths = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise InputError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in the folder", source=folder)
    return paths


def read_gray(path: str | Path) -> np.ndarray:
    """An 8-bit grey image, or InputError naming the file."""
    return read_image(path, cv2.IMREAD_GRAYSCALE)


SIZE_CHECK_IMAGES = 3     # images a checkerboard target's size is checked on (``check_checkerboard_size``)
LAYOUT_CHECK_IMAGES = 5   # cornerless images a ChArUco target is retried on (``check_charuco_layout``)


def check_checkerboard_size(target: Target, checked: list[tuple[str, np.ndarray, str]], *, source) -> None:
    """Refuse a checkerboard target one column or row short of the board in the images.

    ``checked``: (name, grey image, detection method) of up to ``SIZE_CHECK_IMAGES`` images where the
    target was found. Where most of them show a board with one more column or row of inner corners
    (``larger_checkerboard``), the target file names a part of the printed board: the calibration would
    run on a sub-board whose origin can shift by a square between images (harmless to a camera's
    intrinsics, not to a board pose or a hand-eye).

    Raises:
        InputError: naming ``source``, the images and both sizes.
    """
    if getattr(target, "kind", None) != "checkerboard" or not checked:
        return
    hits = [(name, size) for name, gray, method in checked
            if (size := larger_checkerboard(target, gray, method=method)) is not None]
    if 2 * len(hits) > len(checked):
        c, r = hits[0][1]
        raise InputError(f"{', '.join(n for n, _ in hits)} show a checkerboard of {c}x{r} inner corners where the "
                         f"target says {target.cols}x{target.rows}: fix targetCols / targetRows in the target file "
                         "(inner corners, one fewer than squares per side)", source=source)


def check_charuco_layout(target: Target, tried: list[tuple[str, np.ndarray]], *, cornerless: int,
                         with_markers: int, source) -> None:
    """Refuse a ChArUco target whose ``legacyPattern`` is not the layout of the printed board.

    With the wrong layout (boards with an even number of rows differ) the markers are found but
    the corners between them are not interpolated, or only in a few poses and then under wrong
    ids: a calibration runs on the few views left. When at least a third of the ``with_markers``
    images with markers are ``cornerless`` (too few corners), the other layout is tried on
    ``tried`` (some of them: detection only); finding the board in most of them is the proof, so
    the trigger can be low (far or blurred boards cost a few detections, never a refusal). The
    layout is never switched silently: the target file is wrong for every other tool too.

    Raises:
        InputError: naming ``source`` (the target file), key ``legacyPattern`` and the value that fits.
    """
    if getattr(target, "kind", None) != "charuco" or not tried or 3 * cornerless < with_markers:
        return
    other = replace(target, legacy=not target.legacy)
    counts = [len(d) for _, gray in tried if isinstance(d := detect(other, gray), Detection)]
    if 2 * len(counts) <= len(tried):
        return
    layout = "legacy" if other.legacy else "OpenCV >= 4.6"
    given, fits = str(target.legacy).lower(), str(other.legacy).lower()
    raise InputError(f"images show the {layout} ChArUco layout: set legacyPattern: {fits} (with {given}, {cornerless} "
                     f"of the {with_markers} images with markers give fewer than {MIN_POINTS} corners; retried with "
                     f"{fits}, {len(counts)} of {len(tried)} of them give {min(counts)}-{max(counts)} corners)",
                     source=source, key="legacyPattern")


class TargetChecks:
    """The checks of a target file against a whole folder, fed image by image during detection.

    A checkerboard one corner short (``check_checkerboard_size``, on the first images where it is
    found) and a ChArUco board of the other layout (``check_charuco_layout``, on the first images
    with markers but too few corners). A few images are kept in memory, no more.
    """

    def __init__(self, target: Target):
        self.target = target
        self.found: list[tuple[str, np.ndarray, str]] = []     # (name, grey image, detection method)
        self.cornerless: list[tuple[str, np.ndarray]] = []     # ChArUco markers but too few corners
        self.n_cornerless = 0
        self.with_markers = 0

    def add(self, name: str, gray: np.ndarray, result: Detection | NotFound) -> None:
        """Record one image's detection result."""
        if isinstance(result, Detection):
            self.with_markers += 1
            if len(self.found) < SIZE_CHECK_IMAGES:
                self.found.append((name, gray, result.method))
        elif result.markers:
            self.with_markers += 1
            self.n_cornerless += 1
            if len(self.cornerless) < LAYOUT_CHECK_IMAGES:
                self.cornerless.append((name, gray))

    def run(self, *, images, target_file) -> None:
        """Raise the InputError of the first check that fails (``images``: the image folder,
        ``target_file``: the target file, the sources the messages name)."""
        check_checkerboard_size(self.target, self.found, source=images)
        check_charuco_layout(self.target, self.cornerless, cornerless=self.n_cornerless,
                             with_markers=self.with_markers, source=target_file)


def detect_images(target: Target, paths: Iterable[Path], *, progress: bool = True,
                  target_file: str | Path | None = None
                  ) -> tuple[dict[str, Detection], dict[str, str], tuple[int, int]]:
    """Detect the target in every image.

    Args:
        target: the target.
        paths: the images.
        progress: show a progress bar.
        target_file: the target's file, named by a refusal of its values (``TargetChecks``).

    Returns:
        detections by image name, reasons by image name for images without the target, and the
        image size (width, height).

    Raises:
        InputError: unreadable image, images of different sizes, or a target file that does not
            fit the board in the images (``TargetChecks``).
    """
    paths = list(paths)
    found: dict[str, Detection] = {}
    missing: dict[str, str] = {}
    size = None
    prefer = None
    checks = TargetChecks(target)
    iterator = paths
    if progress:
        from tqdm import tqdm
        iterator = tqdm(paths, desc="detecting", unit="image", leave=False)
    for path in iterator:
        img = read_gray(path)
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif (img.shape[1], img.shape[0]) != size:
            raise InputError(f"image is {img.shape[1]}x{img.shape[0]}, the first image was {size[0]}x{size[1]}",
                             source=path)
        out = detect(target, img, prefer=prefer)
        checks.add(path.name, img, out)
        if isinstance(out, NotFound):
            missing[path.name] = out.reason
        else:
            found[path.name] = out
            prefer = out.method      # the method that worked goes first on the next image
    if paths:
        checks.run(images=paths[0].parent, target_file=target_file)
    return found, missing, size


def calibrate_folder(target: Target, images: str | Path, *, config: IntrinsicsConfig = IntrinsicsConfig(),
                     progress: bool = True, target_file: str | Path | None = None
                     ) -> tuple[IntrinsicsResult, dict[str, str]]:
    """Detect and calibrate. Returns the result and the images without a target (with reasons).

    ``target_file``: the target's file, which a refusal of its values names (``detect_images``).

    Raises:
        InputError: empty folder, unreadable image, target never found, a target file that does
            not fit the board in the images, too few usable views.
    """
    paths = list_images(images)
    found, missing, size = detect_images(target, paths, progress=progress, target_file=target_file)
    if not found:
        first = next(iter(missing.items()))
        raise InputError(f"the {target.kind} target was found in none of the {len(paths)} images "
                         f"({first[0]}: {first[1]})", source=images)
    views = views_from_detections(found, target.object_points())
    if progress:
        import sys
        print(f"calibrating {config.model} from {len(views)} views (refinement, outlier rejection, "
              "distortion selection by cross-validation) ...", file=sys.stderr, flush=True)
    try:
        result = calibrate_intrinsics(views, width=size[0], height=size[1], config=config)
    except ValueError as exc:
        raise InputError(f"{exc} (target found in {len(found)} of {len(paths)} images)", source=images) from None
    result.detection_methods = {name: d.method for name, d in found.items()}
    return result, missing


def calibration_block(result: IntrinsicsResult, *, target: Target, images: str | Path,
                      images_not_found: dict[str, str]) -> dict:
    """The ``calibration.intrinsics`` record for the rig file, and the covariance for perturbation."""
    std = result.std
    block = {
        "method": "anyviewmeter calib intrinsics (OpenCV init + joint LM refinement)",
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "images": str(Path(images).resolve()),
        "target": target_to_dict(target),
        "model": result.camera.model,
        "distortion_estimated": list(result.distortion_terms),
        "model_selection": result.selection,
        "rms_px": result.rms_px,
        "per_view_rms_px": result.per_view_rms_px,
        "std": std,
        "views_used": result.views_used,
        "views_rejected": result.views_rejected,
        "corners_rejected": result.corners_rejected,
        "images_without_target": images_not_found,
        "detection_methods": dict(sorted(result.detection_methods.items())),
        "coverage_fraction": result.coverage_fraction,
        "poorly_constrained_regions": result.poorly_constrained,
        "warnings": list(result.warnings),
        "std_source": result.std_source,
    }
    if result.whole_procedure is not None:
        block["whole_procedure_jackknife"] = result.whole_procedure
    if result.cross_validation is not None:
        block["cross_validation_diff_px"] = {k: v for k, v in result.cross_validation.items() if k != "map_px"}
    if result.uncertainty_px is not None:
        u = result.uncertainty_px[np.isfinite(result.uncertainty_px)]
        block["projection_uncertainty_px"] = {"median": float(np.median(u)), "max": float(u.max())}
    return block
