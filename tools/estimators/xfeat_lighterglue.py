"""XFeat keypoints matched by LighterGlue, the small LightGlue the XFeat authors trained.

Same detector as sparse XFeat, but matches come from a 6-layer attention matcher instead of
nearest neighbours, which recovers far more correct matches under wide baselines.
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
from tools.estimators.lightglue import build_lightglue, lightglue_matches, lightglue_weight_spec
from tools.estimators.weights import WeightSpec
from tools.estimators.xfeat import XFEAT_WEIGHTS, build_xfeat, xfeat_features


class XFeatLighterGlueConfig(EstimatorConfig):
    # XFeat's native operating resolution.
    long_side: int | None = Field(640, ge=32)
    # Keypoints per image fed to the matcher; attention cost grows with its square.
    max_keypoints: int = Field(2048, ge=8)
    # LighterGlue match-confidence threshold (reference min_conf 0.1).
    filter_threshold: float = Field(0.1, ge=0, le=1)


class XFeatLighterGlueEstimator(Estimator[XFeatLighterGlueConfig]):
    config_model: ClassVar[type[EstimatorConfig]] = XFeatLighterGlueConfig
    default_name: ClassVar[str] = "xfeat_lighterglue"
    base_traits: ClassVar[dict[str, str]] = {
        "kind": "learned",
        "density": "sparse",
        "detector": "xfeat",
        "descriptor": "xfeat-64",
        "matcher": "lighterglue",
    }

    @property
    def description(self) -> str:
        return (
            "XFeat keypoints matched by LighterGlue (a small learned attention matcher), at "
            f"{self.config.long_side} px long side. Learned matching makes it far more robust "
            "than XFeat+MNN to wide baselines, at a few times the cost."
        )

    def weight_specs(self) -> dict[str, WeightSpec]:
        return {"extractor": XFEAT_WEIGHTS, "matcher": lightglue_weight_spec("xfeat")}

    def _load(self, weights: dict[str, Path]) -> Any:
        return (
            build_xfeat(weights["extractor"]),
            build_lightglue(
                "xfeat", weights["matcher"], filter_threshold=self.config.filter_threshold
            ),
        )

    @torch.inference_mode()
    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        extractor, matcher = self._models
        with timer.stage("extract"):
            f0 = xfeat_features(extractor, image0, self.config.max_keypoints)
            f1 = xfeat_features(extractor, image1, self.config.max_keypoints)
        with timer.stage("match"):
            return lightglue_matches(
                matcher,
                f0["keypoints"],
                f0["descriptors"],
                image0.size,
                f1["keypoints"],
                f1["descriptors"],
                image1.size,
            )
