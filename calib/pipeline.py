"""Image folders to calibrations: reading, detecting with reasons, and the rig-file record."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from rigtools.errors import InputError
from rigtools.io import read_image

from .detect import Detection, NotFound, detect, larger_checkerboard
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


def detect_images(target: Target, paths: Iterable[Path], *, progress: bool = True
                  ) -> tuple[dict[str, Detection], dict[str, str], tuple[int, int]]:
    """Detect the target in every image.

    Returns:
        detections by image name, reasons by image name for images without the target, and the
        image size (width, height).

    Raises:
        InputError: unreadable image, or images of different sizes.
    """
    paths = list(paths)
    found: dict[str, Detection] = {}
    missing: dict[str, str] = {}
    size = None
    prefer = None
    checked: list[tuple[str, np.ndarray, str]] = []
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
        if isinstance(out, NotFound):
            missing[path.name] = out.reason
        else:
            found[path.name] = out
            prefer = out.method      # the method that worked goes first on the next image
            if len(checked) < SIZE_CHECK_IMAGES:
                checked.append((path.name, img, out.method))
    if paths:
        check_checkerboard_size(target, checked, source=paths[0].parent)
    return found, missing, size


def calibrate_folder(target: Target, images: str | Path, *, config: IntrinsicsConfig = IntrinsicsConfig(),
                     progress: bool = True) -> tuple[IntrinsicsResult, dict[str, str]]:
    """Detect and calibrate. Returns the result and the images without a target (with reasons).

    Raises:
        InputError: empty folder, unreadable image, target never found, too few usable views.
    """
    paths = list_images(images)
    found, missing, size = detect_images(target, paths, progress=progress)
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
