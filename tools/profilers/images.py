"""The two images of a pair at the profile resolution, decoded once and shared by every profiler.

Profiles are computed at a fixed long side (640 px by default), up- or down-sampling as needed,
so that resolution-dependent features (corner counts, Laplacian variance, pixel thresholds) mean
the same thing on every data set. K is scaled with the images.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tools.core.images import load_rgb, to_gray, to_original_pixels, to_rgb8
from tools.core.pose import scale_intrinsics

PROFILE_LONG_SIDE = 640
"""Long side, in pixels, that every profiler works at."""


@dataclass
class ProfileView:
    """One image at the profile resolution.

    ``rgb``: (H, W, 3) uint8; ``gray``: (H, W) uint8; ``K``: 3×3 intrinsics in profile pixels;
    ``scale``: (sx, sy) = profile size / original size; ``original_size``: (width, height) of the
    file. Smaller copies for cheap statistics come from :meth:`thumbnail` and are memoised, so
    the flow, scene and appearance tools share one 160-px resize.
    """

    rgb: np.ndarray
    gray: np.ndarray
    K: np.ndarray
    scale: tuple[float, float]
    original_size: tuple[int, int]
    _thumbnails: dict[tuple[int, bool], np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in profile pixels."""
        return self.gray.shape[1], self.gray.shape[0]

    @property
    def diagonal(self) -> float:
        width, height = self.size
        return float(np.hypot(width, height))

    def thumbnail(self, long_side: int, gray: bool = False) -> np.ndarray:
        """This view resized (area interpolation) to ``long_side`` px, RGB or gray; memoised."""
        key = (long_side, gray)
        if key not in self._thumbnails:
            source = self.gray if gray else self.rgb
            height, width = source.shape[:2]
            factor = long_side / max(height, width)
            size = (max(1, round(width * factor)), max(1, round(height * factor)))
            self._thumbnails[key] = cv2.resize(source, size, interpolation=cv2.INTER_AREA)
        return self._thumbnails[key]

    def to_original(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) profile pixels → (N, 2) pixels of the original file."""
        return to_original_pixels(points, self.scale)


@dataclass
class PairImages:
    """Both views of a pair at the profile resolution; ``source`` identifies where they came
    from (file paths, or a caller-chosen label for in-memory arrays) so a cached copy is only
    reused for the same pair and resolution."""

    view0: ProfileView
    view1: ProfileView
    source: tuple[str, str, int]

    @property
    def views(self) -> tuple[ProfileView, ProfileView]:
        return self.view0, self.view1


def make_view(
    image: np.ndarray, K: np.ndarray, long_side: int = PROFILE_LONG_SIDE, name: str = "image"
) -> ProfileView:
    """Resize any image array (gray, RGB, RGBA; any dtype) so its long side is ``long_side``."""
    rgb = to_rgb8(image, name=name)
    height, width = rgb.shape[:2]
    factor = long_side / max(height, width)
    new_w, new_h = max(1, round(width * factor)), max(1, round(height * factor))
    if (new_w, new_h) != (width, height):
        interpolation = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, (new_w, new_h), interpolation=interpolation)
    sx, sy = new_w / width, new_h / height
    K_scaled = scale_intrinsics(np.asarray(K, dtype=np.float64), sx, sy)
    return ProfileView(
        rgb=rgb, gray=to_gray(rgb), K=K_scaled, scale=(sx, sy), original_size=(width, height)
    )


def pair_from_arrays(
    image0: np.ndarray,
    image1: np.ndarray,
    K0: np.ndarray,
    K1: np.ndarray,
    long_side: int = PROFILE_LONG_SIDE,
    source: tuple[str, str] = ("<array0>", "<array1>"),
) -> PairImages:
    """Build :class:`PairImages` from in-memory arrays (tests, callers that already decoded)."""
    return PairImages(
        make_view(image0, K0, long_side, "image0"),
        make_view(image1, K1, long_side, "image1"),
        (*source, long_side),
    )


def load_pair(
    image0: str | Path,
    image1: str | Path,
    K0: np.ndarray,
    K1: np.ndarray,
    long_side: int = PROFILE_LONG_SIDE,
) -> PairImages:
    """Decode two image files (raises :class:`tools.core.images.ImageLoadError`)."""
    return pair_from_arrays(
        load_rgb(image0), load_rgb(image1), K0, K1, long_side, (str(image0), str(image1))
    )
