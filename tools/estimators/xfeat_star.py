"""XFeat* (semi-dense): kornia's ``match_xfeat_star`` on the packaged XFeat network.

Coarse descriptors of the most reliable cells at two scales (0.6× and 1.3×), batched mutual
nearest neighbours, then the fine-matcher MLP refines each match to sub-pixel (Potje et al.,
CVPR 2024). Many more matches than sparse XFeat, which helps on low texture and blur.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import torch
from pydantic import Field

from tools.estimators.base import (
    Estimator,
    EstimatorConfig,
    Matches,
    StageTimer,
    WorkingImage,
)
from tools.estimators.models import image_to_tensor
from tools.estimators.weights import WeightSpec
from tools.estimators.xfeat import XFEAT_WEIGHTS, build_xfeat


class XFeatStarConfig(EstimatorConfig):
    # Working resolution of the dense extraction (then rescaled by 0.6 and 1.3 internally).
    long_side: int | None = Field(640, ge=32)
    # Coarse cells kept over both scales, by reliability (the reference uses 10000 for XFeat*).
    max_keypoints: int = Field(6000, ge=8)


class XFeatStarEstimator(Estimator[XFeatStarConfig]):
    config_model: ClassVar[type[EstimatorConfig]] = XFeatStarConfig
    default_name: ClassVar[str] = "xfeat_star"
    base_traits: ClassVar[dict[str, str]] = {
        "kind": "learned",
        "density": "semi-dense",
        "detector": "none (reliability map)",
        "descriptor": "xfeat-64 coarse + fine refinement",
        "matcher": "mnn+refine",
    }

    @property
    def description(self) -> str:
        return (
            "XFeat* semi-dense matching: multi-scale coarse XFeat features, mutual nearest "
            f"neighbours and learned sub-pixel refinement, at {self.config.long_side} px long "
            "side. Many matches; helps on low texture and blur."
        )

    def weight_specs(self) -> dict[str, WeightSpec]:
        return {"extractor": XFEAT_WEIGHTS}

    def _load(self, weights: dict[str, Path]) -> Any:
        return build_xfeat(weights["extractor"])

    @torch.inference_mode()
    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        # kornia's public match_xfeat_star fuses extraction, matching and refinement; the
        # stages are timed as one "match" stage rather than reaching into private helpers.
        with timer.stage("match"):
            points0, points1 = self._models.match_xfeat_star(
                image_to_tensor(image0.image),
                image_to_tensor(image1.image),
                top_k=self.config.max_keypoints,
            )
        return Matches(points0.double().numpy(), points1.double().numpy(), None, 0, 0)
