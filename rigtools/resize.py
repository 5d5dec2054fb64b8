"""How a camera's frames become the model's input: the size decision, the pixels and the camera.

One place for it, shared by ``predict`` (adapter), the dataset loader (training, ``eval``) and the
calibration sweep, so every path feeds a checkpoint the same pixels and the same token rays.

``square``: every view stretched to S x S (OpenCV INTER_AREA), the project's own models' input.
``smart``: Qwen-VL's ``smart_resize`` (aspect kept, sides multiples of 32, PIL bicubic), as
Robometer and LeRobot feed frames; the token grid then follows the camera's aspect ratio.
Either way the model-input camera is ``Camera.resized(w, h)`` (a plain stretch, CONTRACT.md's
``u' = sx*(u+0.5) - 0.5``), which ``camera_token_rays(camera, T, image_size=(h, w))`` applies.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from .camera import Camera

ResizeMode = Literal["smart", "square"]
# qwen_vl_utils for Qwen3-VL (image_patch_size 16): factor 32, 4 to 16384 tokens per image.
QWEN_FACTOR_PX = 32
QWEN_MIN_PIXELS = 4 * QWEN_FACTOR_PX ** 2
QWEN_MAX_PIXELS = 16384 * QWEN_FACTOR_PX ** 2
QWEN_MAX_RATIO = 200


def smart_resize(height_px: int, width_px: int, *, factor: int = QWEN_FACTOR_PX, min_pixels: int = QWEN_MIN_PIXELS,
                 max_pixels: int = QWEN_MAX_PIXELS) -> tuple[int, int]:
    """Qwen-VL's input size (height, width) for an image: both multiples of ``factor``, the aspect
    ratio kept as closely as rounding allows, the area within [min_pixels, max_pixels].

    The semantics of ``qwen_vl_utils.smart_resize``, which Robometer's collator and LeRobot's
    processor reach through ``fetch_image`` (the processor then runs with ``do_resize=False``):
    each side rounded to the nearest multiple (Python's round: halves to even), then scaled down
    (floor) or up (ceil) when the area is out of range. 320 x 240 -> 256 x 320 (h, w).
    """
    if max(height_px, width_px) / min(height_px, width_px) > QWEN_MAX_RATIO:
        raise ValueError(f"aspect ratio above {QWEN_MAX_RATIO}")
    h = max(factor, round(height_px / factor) * factor)
    w = max(factor, round(width_px / factor) * factor)
    if h * w > max_pixels:
        beta = math.sqrt(height_px * width_px / max_pixels)
        h = math.floor(height_px / beta / factor) * factor
        w = math.floor(width_px / beta / factor) * factor
    elif h * w < min_pixels:
        beta = math.sqrt(min_pixels / (height_px * width_px))
        h = math.ceil(height_px * beta / factor) * factor
        w = math.ceil(width_px * beta / factor) * factor
    return h, w


def resize_qwen(images: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, h, w, 3) uint8 with PIL's bicubic filter (``Image.resize``'s
    default for RGB, which ``fetch_image`` uses)."""
    from PIL import Image

    h, w = size_hw
    return np.stack([np.asarray(Image.fromarray(im).resize((w, h), resample=Image.BICUBIC)) for im in images])


def input_hw(camera: Camera, *, resize: ResizeMode, image_size: int) -> tuple[int, int]:
    """The model-input (height, width) of a camera's frames: (S, S) for ``square`` (S =
    ``image_size``), ``smart_resize`` of the camera's size for ``smart``."""
    if resize == "smart":
        return smart_resize(camera.height, camera.width)
    if resize != "square":
        raise ValueError(f"unknown resize mode {resize!r} (smart or square)")
    return image_size, image_size


def resize_frames(images: np.ndarray, size_hw: tuple[int, int], *, resize: ResizeMode) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, h, w, 3) uint8: PIL bicubic for ``smart`` (as upstream), OpenCV
    INTER_AREA for ``square``."""
    if resize == "smart":
        return resize_qwen(images, size_hw)
    import cv2

    h, w = size_hw
    return np.stack([cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in images])

