"""LoFTR (kornia): detector-free transformer matching — an adapter for user-provided weights.

LoFTR (Sun et al., CVPR 2021) matches coarse 1/8-resolution cells with linear attention and
refines them at 1/2 resolution; it is one of the original paper's estimators. Its weights do
not ship in any installed package, so this estimator is unavailable until ``loftr_outdoor.ckpt``
is in ``POSEAGENT_WEIGHTS`` (or given with ``weights={"matcher": path}``, or downloadable with
``POSEAGENT_ALLOW_DOWNLOAD=1``). The loading code is the real one: the test suite saves a
randomly initialised checkpoint and runs it through the same path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import torch
from kornia.feature import LoFTR
from kornia.feature.loftr.loftr import urls as LOFTR_URLS
from pydantic import Field

from tools.estimators.base import (
    Estimator,
    EstimatorConfig,
    Matches,
    StageTimer,
    WorkingImage,
)
from tools.estimators.models import cached_model, gray_to_tensor, load_checkpoint, load_into
from tools.estimators.weights import WeightSpec

LOFTR_WEIGHTS = WeightSpec(
    filename="loftr_outdoor.ckpt",
    hub_filename="loftr_outdoor.ckpt",
    urls=tuple(LOFTR_URLS["outdoor"]),
    licence="Apache-2.0 (zju3dv/LoFTR)",
)

# kornia reports LoFTR keypoints in the reference implementation's frame, where pixel (x, y)
# has its centre at (x + 0.5, y + 0.5); this project puts pixel centres at integers.
REFERENCE_FRAME_OFFSET = 0.5


def build_loftr(path: Path) -> LoFTR:
    """kornia's LoFTR (outdoor configuration) with the checkpoint at ``path`` (cached).

    Accepts a Lightning checkpoint (``{"state_dict": ...}``, as LoFTR's releases are) or a bare
    state dict; kornia's ``load_state_dict`` strips the ``matcher.`` prefix of the releases.
    """

    def build() -> LoFTR:
        state = load_checkpoint(path)
        state_dict = state.get("state_dict", state)
        model = LoFTR(pretrained=None)
        load_into(model, dict(state_dict), path)
        return model

    return cached_model(("loftr", str(path)), build)


class LoftrConfig(EstimatorConfig):
    # LoFTR's outdoor model is usually evaluated around 640-840 px long side on a GPU.
    long_side: int | None = Field(640, ge=32)
    # Coarse dual-softmax confidence a match must exceed (kornia's default 0.2).
    min_confidence: float = Field(0.2, ge=0, le=1)


class LoftrEstimator(Estimator[LoftrConfig]):
    config_model: ClassVar[type[EstimatorConfig]] = LoftrConfig
    default_name: ClassVar[str] = "loftr"
    base_traits: ClassVar[dict[str, str]] = {
        "kind": "learned",
        "density": "semi-dense",
        "detector": "none (coarse grid)",
        "descriptor": "loftr-transformer",
        "matcher": "dual-softmax+refine",
    }
    # The coarse grid has a stride of 8; multiples of 8 keep cells aligned with pixels.
    size_multiple: ClassVar[int] = 8

    @property
    def description(self) -> str:
        return (
            "LoFTR detector-free transformer matching (outdoor weights), at "
            f"{self.config.long_side} px long side. Dense-ish matches on low texture and "
            "repetitive structure; needs user-provided weights."
        )

    def weight_specs(self) -> dict[str, WeightSpec]:
        return {"matcher": LOFTR_WEIGHTS}

    def _load(self, weights: dict[str, Path]) -> Any:
        return build_loftr(weights["matcher"])

    @torch.inference_mode()
    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        with timer.stage("match"):
            out = self._models(
                {"image0": gray_to_tensor(image0.image), "image1": gray_to_tensor(image1.image)}
            )
        keep = out["confidence"] > self.config.min_confidence
        points0 = out["keypoints0"][keep].double().numpy() - REFERENCE_FRAME_OFFSET
        points1 = out["keypoints1"][keep].double().numpy() - REFERENCE_FRAME_OFFSET
        return Matches(points0, points1, out["confidence"][keep].double().numpy(), 0, 0)
