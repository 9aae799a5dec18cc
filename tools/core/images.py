"""Image loading and normalisation shared by every estimator and profiler.

Whatever the file holds (grayscale, RGBA, 16-bit, palette), callers get an 8-bit RGB array, so
odd inputs are handled once here instead of in every estimator.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tools.core.pose import scale_intrinsics

MIN_IMAGE_SIDE = 32
MAX_IMAGE_PIXELS = 80_000_000


class ImageLoadError(ValueError):
    """The file is missing, unreadable, or not an image we can use. The message names the file."""


def to_rgb8(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Convert any 2-D/3-D array (gray, RGB, RGBA; uint8/uint16/float) to HxWx3 uint8 RGB."""
    array = np.asarray(image)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] not in (3, 4)):
        raise ImageLoadError(f"{name}: unsupported image shape {array.shape}")
    if array.dtype == np.uint16:
        array = (array / 257.0).round().astype(np.uint8)
    elif array.dtype != np.uint8:
        array = array.astype(np.float64)
        if not np.all(np.isfinite(array)):
            raise ImageLoadError(f"{name}: image has non-finite pixels")
        scale = 255.0 if array.max(initial=0.0) <= 1.0 else 1.0
        array = np.clip(array * scale, 0, 255).round().astype(np.uint8)
    if array.ndim == 2:
        return np.ascontiguousarray(np.stack([array] * 3, axis=-1))
    return np.ascontiguousarray(array[:, :, :3])


def load_rgb(path: str | Path) -> np.ndarray:
    """Read an image file as HxWx3 uint8 RGB, whatever its channel count or bit depth."""
    path = Path(path)
    if not path.is_file():
        raise ImageLoadError(f"image file not found: {path}")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ImageLoadError(f"cannot decode image file (corrupt or unsupported format): {path}")
    if raw.ndim == 3 and raw.shape[2] == 4:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGRA2RGBA)
    elif raw.ndim == 3 and raw.shape[2] == 3:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGR2RGB)
    image = to_rgb8(raw, name=str(path))
    check_image_size(image, str(path))
    return image


def check_image_size(image: np.ndarray, name: str) -> None:
    height, width = image.shape[:2]
    if min(height, width) < MIN_IMAGE_SIDE:
        raise ImageLoadError(
            f"{name}: image is {width}x{height}, smaller than {MIN_IMAGE_SIDE} px on a side"
        )
    if height * width > MAX_IMAGE_PIXELS:
        raise ImageLoadError(
            f"{name}: image is {width}x{height}, more than {MAX_IMAGE_PIXELS} pixels"
        )


def to_gray(image_rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY)


def resize_long_side(
    image: np.ndarray, K: np.ndarray, long_side: int | None
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Resize so the longer side is ``long_side`` px (None keeps the size), scaling K to match.

    Returns (image, K_scaled, (scale_x, scale_y)); pixel coordinates in the resized image map back
    to the original by ``(u + 0.5) / scale - 0.5``.
    """
    height, width = image.shape[:2]
    if long_side is None or max(height, width) == long_side:
        return image, np.asarray(K, dtype=np.float64), (1.0, 1.0)
    factor = long_side / max(height, width)
    new_w, new_h = max(1, round(width * factor)), max(1, round(height * factor))
    interpolation = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (new_w, new_h), interpolation=interpolation)
    sx, sy = new_w / width, new_h / height
    return resized, scale_intrinsics(K, sx, sy), (sx, sy)


def to_original_pixels(points: np.ndarray, scale: tuple[float, float]) -> np.ndarray:
    """Map (N, 2) pixel coordinates of a resized image back to the original image."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    sx, sy = scale
    return np.stack([(points[:, 0] + 0.5) / sx - 0.5, (points[:, 1] + 0.5) / sy - 0.5], axis=1)
