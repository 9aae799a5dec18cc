"""``profile_quality``: blur, exposure, contrast, entropy and corner statistics of each image.

Cheap per-image statistics at the profile resolution that tell a ranker how much signal a
detector will find (a blurred or dark image favours learned detectors over FAST/ORB) and how
differently the two images were captured (cross-view differences).
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.profilers.base import (
    ProfileResult,
    ProfilerTool,
    combine_views,
    feature_output_model,
)
from tools.profilers.grid import grid_uniformity
from tools.profilers.images import PairImages

QualityOutput = feature_output_model("profile_quality", "QualityOutput")


class QualityConfig(BaseModel):
    """Settings of :class:`QualityProfiler`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # FAST intensity threshold (gray levels); 20 is OpenCV's ORB default, so FAST counts predict
    # what ORB will detect.
    fast_threshold: int = Field(20, ge=1, le=255)
    # Cells per side of the grid the corner spread is measured on.
    grid_cells: int = Field(8, ge=2)


def image_quality(
    gray: np.ndarray, config: QualityConfig, fast: cv2.FastFeatureDetector
) -> dict[str, float]:
    """Per-image statistics of a (H, W) uint8 gray image, keyed by the schema's base names."""
    laplacian_var = float(cv2.Laplacian(gray, cv2.CV_32F).var())
    mean, std = cv2.meanStdDev(gray)
    mean_level, std_level = float(mean[0, 0]) / 255.0, float(std[0, 0]) / 255.0
    histogram = np.bincount(gray.ravel(), minlength=256).astype(np.float64)
    probabilities = histogram[histogram > 0] / histogram.sum()
    points = np.array([kp.pt for kp in fast.detect(gray, None)], dtype=np.float64).reshape(-1, 2)
    return {
        "sharpness": float(np.log10(1.0 + laplacian_var)),
        "brightness_mean": mean_level,
        "brightness_std": std_level,
        "contrast": std_level / mean_level if mean_level > 0 else 0.0,
        "entropy": float(-(probabilities * np.log2(probabilities)).sum()),
        "fast_count": float(len(points)),
        "fast_uniformity": grid_uniformity(
            points, (gray.shape[1], gray.shape[0]), config.grid_cells
        ),
    }


class QualityProfiler(ProfilerTool):
    """Image quality and texture of both views and their cross-view differences."""

    tool_name = "profile_quality"
    output_model = QualityOutput

    def __init__(self, config: QualityConfig | None = None) -> None:
        super().__init__(
            "Per-image blur (Laplacian variance), brightness, contrast, entropy, "
            "FAST corner count and spread, and their cross-view differences."
        )
        self.config = config or QualityConfig()

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        fast = cv2.FastFeatureDetector.create(
            threshold=self.config.fast_threshold, nonmaxSuppression=True
        )
        first, second = (image_quality(view.gray, self.config, fast) for view in images.views)
        return ProfileResult(combine_views(first, second, {"fast_count": "abslogratio"}))
