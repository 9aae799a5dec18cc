"""``profile_xfeat``: learned-matcher statistics from XFeat (match count, confidence, overlap).

The paper profiled with LoFTR and SuperPoint on a GPU; XFeat is the learned matcher that runs
here in ~50 ms an image on one CPU core. The network, its weights and the extraction/matching
functions are the ``xfeat`` estimator's own (:mod:`tools.estimators.xfeat`), with the same
settings, so the profile's matches are the ones that estimator would compute at 640 px and are
left in the run cache for reuse:

- ``correspondences/profile_xfeat``: :class:`~tools.core.candidate.Correspondences` in
  ORIGINAL pixels, scores = cosine similarity, inliers = OpenCV essential-matrix RANSAC mask;
- ``profile/xfeat_features``: :class:`XFeatFeatures` (keypoints, scores, descriptors per
  image), which ``profile_appearance`` pools into a global descriptor.

torch and kornia are imported only when the tool first runs, so importing this module (e.g. for
:class:`XFeatFeatures`) stays cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.core.candidate import Correspondences
from tools.profilers import cache
from tools.profilers.base import NAN, ProfileResult, ProfilerTool, feature_output_model
from tools.profilers.grid import grid_occupancy
from tools.profilers.images import PairImages
from tools.profilers.two_view import GeometryConfig, two_view_stats

XFeatOutput = feature_output_model("profile_xfeat", "XFeatOutput")


@dataclass(frozen=True)
class XFeatFeatures:
    """Sparse XFeat features of both images of a pair, in profile pixels.

    ``keypoints``: two (N_i, 2) arrays; ``scores``: two (N_i,) arrays; ``descriptors``: two
    (N_i, 64) unit-norm float32 arrays; ``source``: the :attr:`PairImages.source` they belong to.
    """

    keypoints: tuple[np.ndarray, np.ndarray]
    scores: tuple[np.ndarray, np.ndarray]
    descriptors: tuple[np.ndarray, np.ndarray]
    source: tuple[str, str, int]

    def pooled_distance(self) -> float:
        """Cosine distance of the mean-pooled descriptors (a global appearance embedding)."""
        if any(len(d) == 0 for d in self.descriptors):
            return NAN
        a, b = (d.astype(np.float64).mean(axis=0) for d in self.descriptors)
        norms = float(np.linalg.norm(a) * np.linalg.norm(b))
        return 1.0 - float(a @ b) / norms if norms > 0 else NAN


def mutual_nearest_neighbours(
    descriptors0: np.ndarray, descriptors1: np.ndarray, min_similarity: float = -1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mutual nearest neighbours of unit descriptors by cosine similarity.

    Same result as :func:`tools.estimators.models.mutual_nearest_neighbours`, about twice as
    fast on a CPU: the reverse argmax runs along the rows of a transposed copy, because an
    argmax down the columns is a strided reduction (kornia notes the same in ``_batch_match``).

    Args:
        descriptors0: (N0, D) unit descriptors of image 0.
        descriptors1: (N1, D) unit descriptors of image 1.
        min_similarity: a match must exceed this cosine similarity (-1 keeps all mutual pairs).

    Returns:
        (idx0, idx1, similarity): (M,) indices into each set and (M,) float64 similarities.
    """
    import torch

    if len(descriptors0) == 0 or len(descriptors1) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    with torch.inference_mode():
        similarity = torch.from_numpy(descriptors0) @ torch.from_numpy(descriptors1).T
        best_values, best01 = similarity.max(dim=1)
        best10 = similarity.T.contiguous().max(dim=1).indices
        idx0 = torch.arange(len(descriptors0))
        keep = (best10[best01] == idx0) & (best_values > min_similarity)
        return (idx0[keep].numpy(), best01[keep].numpy(), best_values[keep].double().numpy())


class XFeatProfileConfig(BaseModel):
    """Settings of :class:`XFeatProfiler`. Extraction settings that are not here come from the
    ``xfeat`` estimator's config, so the two produce the same matches."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Checkpoint path or folder; None resolves the packaged weights like the estimator does.
    weights: str | None = None
    # Keypoints extracted per image; None: the xfeat estimator's ``max_keypoints`` (4096), so the
    # cached ``profile/xfeat_features`` are what that estimator extracts from an image whose long
    # side is at least 640 px (it does not upscale smaller ones; the profile does).
    max_keypoints: int | None = Field(None, ge=8)
    # The strongest keypoints of each image that the profile matches: mutual nearest neighbours
    # cost O(N²) (4096: ~120 ms a pair on one core, 2048: ~30 ms), and the profile needs match
    # statistics, not the most matches.
    match_keypoints: int = Field(2048, ge=8)
    # Matches at or above this cosine similarity count as confident (confidence statistics and,
    # with the RANSAC inlier mask, the visual-overlap grid).
    high_confidence: float = Field(0.9, ge=-1, le=1)
    overlap_confidence: float = Field(0.8, ge=-1, le=1)
    grid_cells: int = Field(8, ge=2)
    geometry: GeometryConfig = GeometryConfig()


class XFeatProfiler(ProfilerTool):
    """XFeat match count, confidence statistics, visual overlap and two-view geometry."""

    tool_name = "profile_xfeat"
    output_model = XFeatOutput

    def __init__(self, config: XFeatProfileConfig | None = None) -> None:
        super().__init__(
            "XFeat (learned) mutual-nearest-neighbour matches: count, confidence "
            "statistics, visual overlap on an 8x8 grid, and H/F/E RANSAC geometry."
        )
        self.config = config or XFeatProfileConfig()
        self._model: Any = None
        self._unavailable: str | None = None

    def availability(self) -> tuple[bool, str]:
        """Whether the weights can be found (no loading, no download)."""
        from tools.estimators.weights import locate_weights
        from tools.estimators.xfeat import XFEAT_WEIGHTS

        location = locate_weights(XFEAT_WEIGHTS, self.config.weights)
        return location.available, location.reason

    def setup(self) -> None:
        """Load the estimator's XFeat network once (shared process-wide with the estimator)."""
        if self._model is not None or self._unavailable is not None:
            return
        from tools.estimators.weights import WeightsUnavailableError, locate_weights
        from tools.estimators.xfeat import XFEAT_WEIGHTS, XFeatConfig, build_xfeat

        try:
            path: Path = locate_weights(XFEAT_WEIGHTS, self.config.weights).resolve()
            self._model = build_xfeat(path, XFeatConfig().detection_threshold)
        except WeightsUnavailableError as e:
            self._unavailable = str(e)

    def _features(self, images: PairImages) -> XFeatFeatures:
        import torch

        from tools.estimators.base import WorkingImage
        from tools.estimators.xfeat import XFeatConfig, xfeat_features

        top_k = self.config.max_keypoints or XFeatConfig().max_keypoints
        extracted = []
        with torch.inference_mode():
            for view in images.views:
                found = xfeat_features(
                    self._model, WorkingImage(view.rgb, view.K, view.scale), top_k
                )
                extracted.append(
                    (
                        found["keypoints"].double().numpy(),
                        found["scores"].float().numpy(),
                        found["descriptors"].float().numpy(),
                    )
                )
        (k0, s0, d0), (k1, s1, d1) = extracted
        return XFeatFeatures((k0, k1), (s0, s1), (d0, d1), images.source)

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        self.setup()
        if self._model is None:
            return ProfileResult({}, "unavailable", f"XFeat weights: {self._unavailable}")
        from tools.estimators.xfeat import XFeatConfig

        config = self.config
        features = self._features(images)
        ctx.cache[cache.XFEAT_FEATURES] = features
        # Keypoints come sorted by score, so a prefix is the strongest ones.
        top = config.match_keypoints
        idx0, idx1, confidence = mutual_nearest_neighbours(
            features.descriptors[0][:top],
            features.descriptors[1][:top],
            XFeatConfig().min_similarity,
        )
        points0 = features.keypoints[0][idx0]
        points1 = features.keypoints[1][idx1]

        view0, view1 = images.views
        stats = two_view_stats(points0, points1, view0.K, view1.K, view0.size, config.geometry)
        ctx.cache[cache.XFEAT_CORRESPONDENCES] = Correspondences.from_arrays(
            view0.to_original(points0), view1.to_original(points1), confidence, stats.inliers
        )
        if stats.R is not None:
            ctx.cache.setdefault(cache.ROTATIONS, {})["xfeat"] = stats.R

        num_keypoints = min(len(k) for k in features.keypoints)
        confident = stats.inliers & (confidence >= config.overlap_confidence)
        overlap0 = grid_occupancy(points0[confident], view0.size, config.grid_cells)
        overlap1 = grid_occupancy(points1[confident], view1.size, config.grid_cells)
        has_matches = len(confidence) > 0
        values = {f"xfeat_{name}": value for name, value in stats.values.items()}
        values.update(
            xfeat_keypoints_min=float(num_keypoints),
            xfeat_matches=float(len(confidence)),
            xfeat_match_ratio=len(confidence) / num_keypoints if num_keypoints else NAN,
            xfeat_conf_mean=float(confidence.mean()) if has_matches else NAN,
            xfeat_conf_std=float(confidence.std()) if has_matches else NAN,
            xfeat_conf_high_frac=float((confidence >= config.high_confidence).mean())
            if has_matches
            else NAN,
            xfeat_overlap_0=overlap0,
            xfeat_overlap_1=overlap1,
            xfeat_overlap_min=min(overlap0, overlap1),
        )
        if len(confidence) < config.geometry.min_matches:
            return ProfileResult(
                values,
                "degenerate",
                f"{len(confidence)} XFeat matches, fewer than "
                f"{config.geometry.min_matches}: geometry features are NaN",
            )
        return ProfileResult(values)
