"""SIFT (OpenCV) with RootSIFT descriptors and Lowe's ratio test: the handcrafted reference.

Scale- and rotation-invariant blob detector; strongest on well-textured, sharp images and on
large in-plane rotations where learned upright features fail. Works near native resolution.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np
from pydantic import Field

from tools.core.images import to_gray
from tools.estimators.base import (
    Estimator,
    EstimatorConfig,
    Matches,
    StageTimer,
    WorkingImage,
)
from tools.estimators.opencv_matching import keypoint_array, ratio_match


class SiftConfig(EstimatorConfig):
    # SIFT is cheap enough to run at (near) native resolution of typical benchmark images.
    long_side: int | None = Field(1024, ge=32)
    # Strongest detections kept per image (OpenCV ``nfeatures``).
    max_keypoints: int = Field(4096, ge=8)
    # DoG contrast threshold; lower finds more (weaker) keypoints in low-texture images.
    contrast_threshold: float = Field(0.04, gt=0)
    # RootSIFT (L1-normalise then square-root) matches better than raw SIFT at no cost.
    root_sift: bool = True
    # Lowe's ratio: keep a match when best < ratio × second-best distance.
    ratio: float = Field(0.8, gt=0, le=1)
    # Additionally require mutual nearest neighbours.
    mutual: bool = False


def root_sift(descriptors: np.ndarray) -> np.ndarray:
    """(N, 128) SIFT → RootSIFT (Arandjelović & Zisserman 2012): Hellinger kernel via L2."""
    l1 = np.abs(descriptors).sum(axis=1, keepdims=True)
    return np.sqrt(descriptors / np.maximum(l1, 1e-12)).astype(np.float32)


class SiftEstimator(Estimator[SiftConfig]):
    config_model: ClassVar[type[EstimatorConfig]] = SiftConfig
    default_name: ClassVar[str] = "sift"
    base_traits: ClassVar[dict[str, str]] = {
        "kind": "handcrafted",
        "density": "sparse",
        "detector": "dog",
        "descriptor": "rootsift",
        "matcher": "nn-ratio",
    }

    @property
    def description(self) -> str:
        return (
            "SIFT keypoints with RootSIFT descriptors and ratio-test matching (OpenCV), "
            f"at {self.config.long_side} px long side. Handcrafted, scale and rotation "
            "invariant: strong on sharp, textured images and large in-plane rotation."
        )

    def _load(self, weights: dict[str, Any]) -> Any:
        config = self.config
        return cv2.SIFT.create(
            nfeatures=config.max_keypoints, contrastThreshold=config.contrast_threshold
        )

    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        config = self.config
        with timer.stage("extract"):
            features = []
            for work in (image0, image1):
                keypoints, descriptors = self._models.detectAndCompute(to_gray(work.image), None)
                if descriptors is not None and config.root_sift:
                    descriptors = root_sift(descriptors)
                features.append((keypoint_array(keypoints), descriptors))
        (points0, desc0), (points1, desc1) = features
        with timer.stage("match"):
            idx0, idx1, score = ratio_match(desc0, desc1, cv2.NORM_L2, config.ratio, config.mutual)
        return Matches(points0[idx0], points1[idx1], score, len(points0), len(points1))
