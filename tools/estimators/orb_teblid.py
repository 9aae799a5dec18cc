"""ORB keypoints with TEBLID descriptors (OpenCV contrib): the fastest estimator.

FAST corners over an image pyramid, described by TEBLID, a boosted binary descriptor learned
from data (Suárez et al. 2021) that matches clearly better than ORB's own rBRIEF at the same
cost. Corner-based, so it complements the blob-based SIFT on man-made, high-contrast scenes.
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
from tools.estimators.opencv_matching import keypoint_array, ratio_match

# TEBLID's sampling-window scale for ORB keypoints, from the OpenCV documentation.
TEBLID_SCALE_FOR_ORB = 1.0


class OrbTeblidConfig(EstimatorConfig):
    # ORB is cheap; a larger image gives more repeatable corners.
    long_side: int | None = Field(1024, ge=32)
    # Keypoints kept per image (ORB ``nfeatures``), best by Harris score.
    max_keypoints: int = Field(5000, ge=8)
    # Pyramid scale step and number of levels (ORB defaults).
    scale_factor: float = Field(1.2, gt=1)
    levels: int = Field(8, ge=1)
    # FAST threshold; lower finds corners in low-contrast images.
    fast_threshold: int = Field(10, ge=1)
    # TEBLID descriptor length: 256 or 512 bits (512 matches slightly better, twice the cost).
    descriptor_bits: int = 256
    # Lowe's ratio on Hamming distances.
    ratio: float = Field(0.85, gt=0, le=1)
    # Additionally require mutual nearest neighbours (binary matches have many near-ties).
    mutual: bool = True


class OrbTeblidEstimator(Estimator[OrbTeblidConfig]):
    config_model: ClassVar[type[EstimatorConfig]] = OrbTeblidConfig
    default_name: ClassVar[str] = "orb_teblid"
    base_traits: ClassVar[dict[str, str]] = {
        "kind": "handcrafted",
        "density": "sparse",
        "detector": "orb-fast",
        "descriptor": "teblid-binary",
        "matcher": "nn-ratio-mutual",
    }

    @property
    def description(self) -> str:
        return (
            "ORB corners with learned binary TEBLID descriptors and mutual ratio-test "
            f"matching (OpenCV), at {self.config.long_side} px long side. Fastest; suits "
            "high-contrast man-made scenes with small viewpoint change."
        )

    def _load(self, weights: dict[str, Any]) -> Any:
        config = self.config
        if config.descriptor_bits not in (256, 512):
            raise ValueError(f"descriptor_bits must be 256 or 512, got {config.descriptor_bits}")
        bits = (
            cv2.xfeatures2d.TEBLID_SIZE_256_BITS
            if config.descriptor_bits == 256
            else cv2.xfeatures2d.TEBLID_SIZE_512_BITS
        )
        orb = cv2.ORB.create(
            nfeatures=config.max_keypoints,
            scaleFactor=config.scale_factor,
            nlevels=config.levels,
            fastThreshold=config.fast_threshold,
        )
        return orb, cv2.xfeatures2d.TEBLID.create(TEBLID_SCALE_FOR_ORB, bits)

    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        config = self.config
        orb, teblid = self._models
        with timer.stage("extract"):
            features = []
            for work in (image0, image1):
                gray = to_gray(work.image)
                keypoints = orb.detect(gray, None)
                descriptors = None
                if keypoints:
                    keypoints, descriptors = teblid.compute(gray, keypoints)
                features.append((keypoint_array(keypoints), descriptors))
        (points0, desc0), (points1, desc1) = features
        with timer.stage("match"):
            idx0, idx1, score = ratio_match(
                desc0, desc1, cv2.NORM_HAMMING, config.ratio, config.mutual
            )
        return Matches(points0[idx0], points1[idx1], score, len(points0), len(points1))
