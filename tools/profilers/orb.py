"""``profile_orb``: ORB cross-check matches and the two-view geometry they support.

ORB is the cheapest handcrafted matcher; how many matches it finds and how well they fit H, F
and E says whether the handcrafted estimators are likely to work on the pair. The matches are
left in the run cache (``correspondences/profile_orb``) for later tools.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.core.candidate import Correspondences
from tools.profilers import cache
from tools.profilers.base import ProfileResult, ProfilerTool, feature_output_model
from tools.profilers.grid import grid_occupancy
from tools.profilers.images import PairImages
from tools.profilers.two_view import GeometryConfig, two_view_stats

OrbOutput = feature_output_model("profile_orb", "OrbOutput")


class OrbConfig(BaseModel):
    """Settings of :class:`OrbProfiler`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Keypoints ORB keeps per image: cross-check matching is O(N²), 1000 keypoints take ~10 ms
    # to match and 2000 ~40 ms, for similar statistics.
    num_features: int = Field(1000, ge=10)
    # Pyramid levels and factor (OpenCV defaults): they define the keypoint sizes that the
    # scale-ratio feature reads.
    num_levels: int = Field(8, ge=1)
    scale_factor: float = Field(1.2, gt=1)
    # Grid for the inlier-overlap feature.
    grid_cells: int = Field(8, ge=2)
    # RANSAC settings shared with the XFeat statistics.
    geometry: GeometryConfig = GeometryConfig()


class OrbProfiler(ProfilerTool):
    """ORB cross-check matching and H/F/E RANSAC statistics on the matches."""

    tool_name = "profile_orb"
    output_model = OrbOutput

    def __init__(self, config: OrbConfig | None = None) -> None:
        super().__init__(
            "ORB cross-check match count, H/F/E RANSAC inlier ratios, H/F ratio, "
            "planarity, recovered rotation, parallax and scale change."
        )
        self.config = config or OrbConfig()

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        config = self.config
        orb = cv2.ORB.create(
            nfeatures=config.num_features,
            scaleFactor=config.scale_factor,
            nlevels=config.num_levels,
        )
        keypoints, descriptors = [], []
        for view in images.views:
            found, described = orb.detectAndCompute(view.gray, None)
            keypoints.append(found)
            descriptors.append(described)
        num_keypoints = min(len(keypoints[0]), len(keypoints[1]))
        matches: list[cv2.DMatch] = []
        if descriptors[0] is not None and descriptors[1] is not None:
            matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
            matches = list(matcher.match(descriptors[0], descriptors[1]))
        points0 = np.array([keypoints[0][m.queryIdx].pt for m in matches]).reshape(-1, 2)
        points1 = np.array([keypoints[1][m.trainIdx].pt for m in matches]).reshape(-1, 2)
        sizes0 = np.array([keypoints[0][m.queryIdx].size for m in matches])
        sizes1 = np.array([keypoints[1][m.trainIdx].size for m in matches])
        scores = 1.0 - np.array([m.distance for m in matches]) / 256.0

        view0, view1 = images.views
        stats = two_view_stats(points0, points1, view0.K, view1.K, view0.size, config.geometry)
        inliers = stats.inliers
        ctx.cache[cache.ORB_CORRESPONDENCES] = Correspondences.from_arrays(
            view0.to_original(points0), view1.to_original(points1), scores, inliers
        )
        if stats.R is not None:
            ctx.cache.setdefault(cache.ROTATIONS, {})["orb"] = stats.R

        values = {f"orb_{name}": value for name, value in stats.values.items()}
        values.update(
            orb_keypoints_min=float(num_keypoints),
            orb_matches=float(len(matches)),
            orb_match_ratio=len(matches) / num_keypoints if num_keypoints else float("nan"),
            orb_overlap_min=min(
                grid_occupancy(points0[inliers], view0.size, config.grid_cells),
                grid_occupancy(points1[inliers], view1.size, config.grid_cells),
            ),
        )
        if inliers.sum() >= 8:
            values["orb_keypoint_scale_ratio"] = abs(
                float(np.log2(np.median(sizes1[inliers] / sizes0[inliers])))
            )
        if len(matches) < config.geometry.min_matches:
            return ProfileResult(
                values,
                "degenerate",
                f"{len(matches)} ORB matches, fewer than "
                f"{config.geometry.min_matches}: geometry features are NaN",
            )
        return ProfileResult(values)
