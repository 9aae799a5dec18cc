"""``profile_summary``: difficulty and degeneracy heuristics from the other tools' features.

A handful of interpretable scores that condense the profile for a reader, a VLM prompt and a
shallow tree: is the pair hard overall, and is the essential matrix ill-posed (plane or pure
rotation, tiny parallax, too few matches)? They are computed from the features already published
in the run (``profile/features``), so this tool runs last and costs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.profilers import cache
from tools.profilers.base import NAN, ProfileResult, ProfilerTool, feature_output_model
from tools.profilers.images import PairImages
from tools.profilers.two_view import rotation_angle_deg

SummaryOutput = feature_output_model("profile_summary", "SummaryOutput")

MATCHERS = ("xfeat", "orb")
"""Matchers whose features the summaries read, most trusted first."""


class SummaryConfig(BaseModel):
    """Scales of the summary heuristics."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Parallax (degrees) at which degeneracy_low_parallax falls to 1/e.
    parallax_scale_deg: float = Field(1.0, gt=0)
    # Essential inliers that count as "enough" (degeneracy_few_matches reaches 0).
    enough_inliers: float = Field(100.0, gt=0)
    # Rotation (degrees) that counts as maximally hard in the difficulty score.
    hard_rotation_deg: float = Field(60.0, gt=0)
    # Sharpness (log10 Laplacian variance) at and above which blur adds no difficulty, and the
    # range over which it ramps up below.
    sharp_level: float = 2.5
    sharp_range: float = Field(2.0, gt=0)


def _first_finite(features: Mapping[str, float], names: list[str]) -> float:
    for name in names:
        value = features.get(name, NAN)
        if math.isfinite(value):
            return value
    return NAN


def _clip01(value: float) -> float:
    return NAN if not math.isfinite(value) else min(1.0, max(0.0, value))


def summarize(
    features: Mapping[str, float], rotations: Mapping[str, np.ndarray], config: SummaryConfig
) -> dict[str, float]:
    """The summary features from published features and recovered rotations (NaN-aware)."""

    def best(field: str) -> float:
        return _first_finite(features, [f"{matcher}_{field}" for matcher in MATCHERS])

    inliers = [features.get(f"{m}_e_inliers", NAN) for m in MATCHERS]
    finite_inliers = [value for value in inliers if math.isfinite(value)]
    few_matches = (
        1.0 - min(1.0, max(finite_inliers) / config.enough_inliers) if finite_inliers else NAN
    )
    homography = _clip01(best("hf_ratio"))
    parallax = best("parallax_deg")
    low_parallax = NAN
    if math.isfinite(parallax):
        low_parallax = math.exp(-parallax / config.parallax_scale_deg)
    # Without any matches the pair is maximally degenerate for correspondence methods.
    if finite_inliers and max(finite_inliers) == 0:
        homography = low_parallax = NAN
    terms = [value for value in (homography, low_parallax, few_matches) if math.isfinite(value)]

    sharpness = min(features.get("sharpness_0", NAN), features.get("sharpness_1", NAN))
    difficulty_terms = [
        1.0 - _first_finite(features, ["xfeat_overlap_min", "orb_overlap_min"]),
        _clip01(best("rotation_deg") / config.hard_rotation_deg),
        _clip01(features.get("appearance_gist_dist", NAN)),
        few_matches,
        _clip01((config.sharp_level - sharpness) / config.sharp_range),
    ]
    finite_terms = [value for value in difficulty_terms if math.isfinite(value)]

    disagreement = NAN
    if all(m in rotations for m in MATCHERS):
        disagreement = rotation_angle_deg(rotations["orb"].T @ rotations["xfeat"])
    return {
        "difficulty": float(np.mean(finite_terms)) if finite_terms else NAN,
        "degeneracy_homography": homography,
        "degeneracy_low_parallax": low_parallax,
        "degeneracy_few_matches": few_matches,
        "degeneracy_score": max(terms) if terms else NAN,
        "rotation_disagreement_deg": disagreement,
    }


class SummaryProfiler(ProfilerTool):
    """Difficulty and degeneracy scores condensed from the other profilers' features."""

    tool_name = "profile_summary"
    output_model = SummaryOutput
    requires = ("profile_quality", "profile_orb", "profile_xfeat", "profile_appearance")

    def __init__(self, config: SummaryConfig | None = None) -> None:
        super().__init__(
            "Difficulty and degeneracy heuristics (plane/pure rotation, low "
            "parallax, few matches) and ORB-vs-XFeat rotation disagreement, from "
            "the features the other profilers published."
        )
        self.config = config or SummaryConfig()

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        features = cache.published_features(ctx.cache)
        rotations = ctx.cache.get(cache.ROTATIONS, {})
        return ProfileResult(summarize(features, rotations, self.config))
