"""AKAZE (OpenCV): nonlinear-scale-space blobs with binary MLDB descriptors.

The nonlinear diffusion keeps edges sharp across scales, so AKAZE holds up better than SIFT
under blur and on smooth, low-texture surfaces; its binary descriptor is fast to match.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
from pydantic import Field

from tools.core.images import to_gray
from tools.estimators.base import (
    Estimator,
    EstimatorConfig,
    Matches,
    StageTimer,
    WorkingImage,
)
from tools.estimators.opencv_matching import keypoint_array, ratio_match, strongest


class AkazeConfig(EstimatorConfig):
    # Working resolution; AKAZE's nonlinear scale space costs more than ORB's pyramid.
    long_side: int | None = Field(1024, ge=32)
    # Detector response threshold (OpenCV default 0.001); lower finds more keypoints.
    threshold: float = Field(0.0005, gt=0)
    # AKAZE has no keypoint budget of its own: keep the strongest this many per image.
    max_keypoints: int = Field(4096, ge=8)
    # Lowe's ratio on Hamming distances.
    ratio: float = Field(0.85, gt=0, le=1)
    # Additionally require mutual nearest neighbours.
    mutual: bool = True


class AkazeEstimator(Estimator[AkazeConfig]):
    config_model: ClassVar[type[EstimatorConfig]] = AkazeConfig
    default_name: ClassVar[str] = "akaze"
    base_traits: ClassVar[dict[str, str]] = {
        "kind": "handcrafted",
        "density": "sparse",
        "detector": "akaze-hessian",
        "descriptor": "mldb-binary",
        "matcher": "nn-ratio-mutual",
    }

    @property
    def description(self) -> str:
        return (
            "AKAZE keypoints in a nonlinear scale space with binary MLDB descriptors and "
            f"mutual ratio-test matching (OpenCV), at {self.config.long_side} px long side. "
            "Handcrafted; more robust than SIFT to blur and smooth surfaces."
        )

    def _load(self, weights: dict[str, Any]) -> Any:
        config = self.config
        return cv2.xfeatures2d.AKAZE.create(threshold=config.threshold)

    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        config = self.config
        with timer.stage("extract"):
            features = []
            for work in (image0, image1):
                gray = to_gray(work.image)
                keypoints = strongest(self._models.detect(gray, None), config.max_keypoints)
                descriptors = None
                if keypoints:
                    keypoints, descriptors = self._models.compute(gray, keypoints)
                features.append((keypoint_array(keypoints), descriptors))
        (points0, desc0), (points1, desc1) = features
        with timer.stage("match"):
            idx0, idx1, score = ratio_match(
                desc0, desc1, cv2.NORM_HAMMING, config.ratio, config.mutual
            )
        return Matches(points0[idx0], points1[idx1], score, len(points0), len(points1))
