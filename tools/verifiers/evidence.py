"""The independent evidence a verifier scores a candidate against: the profile's matches.

The profiling agent leaves ORB and XFeat correspondences, their recovered rotations and its
features in the run context (keys in :mod:`tools.profilers.cache`). They were matched without
any estimator's help, so how well a candidate's epipolar geometry explains them is evidence
the candidate did not produce itself. When the profile did not run in this context (a verifier
called on its own), :func:`gather_evidence` runs the two profiling tools once and leaves their
results in the context for the next candidate of the pair.

:class:`PairEvidence` round-trips through ``.npz`` so training can cache it per pair on disk
and see exactly what a run sees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agentkit.tool import ToolContext
from tools.core.candidate import Correspondences
from tools.profilers import cache
from tools.profilers.base import ProfileInput, ProfilerTool, pair_images
from tools.profilers.images import PROFILE_LONG_SIDE

MATCHERS: tuple[str, ...] = ("orb", "xfeat")
"""The profile matchers whose correspondences the verifier reads, in feature order."""

CORRESPONDENCE_KEYS: dict[str, str] = {
    "orb": cache.ORB_CORRESPONDENCES,
    "xfeat": cache.XFEAT_CORRESPONDENCES,
}
PROFILER_FOR: dict[str, str] = {"orb": "profile_orb", "xfeat": "profile_xfeat"}
FEATURE_PREFIXES: tuple[str, ...] = ("orb_", "xfeat_")


@dataclass(frozen=True)
class MatchSet:
    """One matcher's correspondences in ORIGINAL image pixels.

    ``points0``/``points1``: (N, 2) pixels of image 0 / image 1; ``scores``: (N,) matcher
    confidence; ``inliers``: (N,) bool, the profile's own essential-matrix RANSAC mask (fitted
    without the candidate, so it is independent evidence too).
    """

    points0: np.ndarray
    points1: np.ndarray
    scores: np.ndarray
    inliers: np.ndarray

    @classmethod
    def empty(cls) -> MatchSet:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=bool))

    @classmethod
    def from_correspondences(cls, correspondences: Correspondences) -> MatchSet:
        points0, points1, scores, inliers = correspondences.arrays()
        return cls(points0, points1, scores, inliers)

    def __len__(self) -> int:
        return len(self.points0)


@dataclass(frozen=True)
class PairEvidence:
    """Everything the geometric verifier needs from the pair, independent of any candidate.

    ``matches``: matcher name → :class:`MatchSet` (empty when the matcher found nothing or its
    weights are missing); ``rotations``: matcher → 3×3 ``cam1_from_cam0`` rotation recovered by
    the profile (absent when none); ``features``: the ``orb_*``/``xfeat_*`` profile features.
    """

    matches: dict[str, MatchSet]
    rotations: dict[str, np.ndarray] = field(default_factory=dict)
    features: dict[str, float] = field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        """Write to ``path`` (``.npz``), creating folders; atomic, so a killed build leaves no
        half-written file that a later run would trust."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {}
        for name, match_set in self.matches.items():
            arrays[f"{name}/points0"] = match_set.points0
            arrays[f"{name}/points1"] = match_set.points1
            arrays[f"{name}/scores"] = match_set.scores
            arrays[f"{name}/inliers"] = match_set.inliers
        for name, R in self.rotations.items():
            arrays[f"rotation/{name}"] = R
        names = sorted(self.features)
        arrays["feature_names"] = np.array(names, dtype=str)
        arrays["feature_values"] = np.array([self.features[n] for n in names], dtype=np.float64)
        temporary = path.with_suffix(".tmp.npz")
        np.savez_compressed(temporary, **arrays)
        temporary.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> PairEvidence:
        with np.load(Path(path), allow_pickle=False) as data:
            keys = set(data.files)
            matches = {}
            for name in MATCHERS:
                if f"{name}/points0" in keys:
                    matches[name] = MatchSet(
                        data[f"{name}/points0"].reshape(-1, 2),
                        data[f"{name}/points1"].reshape(-1, 2),
                        data[f"{name}/scores"],
                        data[f"{name}/inliers"].astype(bool),
                    )
                else:
                    matches[name] = MatchSet.empty()
            rotations = {
                key.split("/", 1)[1]: data[key] for key in keys if key.startswith("rotation/")
            }
            names = [str(n) for n in data["feature_names"]]
            values = data["feature_values"]
            features = {n: float(v) for n, v in zip(names, values, strict=True)}
        return cls(matches, rotations, features)


def evidence_from_cache(ctx_cache: dict[str, Any]) -> PairEvidence:
    """The profile's evidence as it sits in a run context (missing parts empty)."""
    matches = {}
    for name in MATCHERS:
        found = ctx_cache.get(CORRESPONDENCE_KEYS[name])
        matches[name] = (
            MatchSet.from_correspondences(found)
            if isinstance(found, Correspondences)
            else MatchSet.empty()
        )
    rotations = {
        name: np.asarray(R, dtype=np.float64)
        for name, R in dict(ctx_cache.get(cache.ROTATIONS, {})).items()
        if name in MATCHERS
    }
    features = {
        name: float(value)
        for name, value in cache.published_features(ctx_cache).items()
        if name.startswith(FEATURE_PREFIXES)
    }
    return PairEvidence(matches, rotations, features)


def _profile_ran(ctx_cache: dict[str, Any], source: tuple[str, str, int]) -> bool:
    images = ctx_cache.get(cache.IMAGES)
    if images is None or getattr(images, "source", None) != source:
        return False
    return all(key in ctx_cache for key in CORRESPONDENCE_KEYS.values())


def gather_evidence(
    image0: str,
    image1: str,
    K0: Sequence[Sequence[float]] | np.ndarray,
    K1: Sequence[Sequence[float]] | np.ndarray,
    ctx: ToolContext,
    profilers: Sequence[ProfilerTool],
) -> PairEvidence:
    """The pair's evidence from ``ctx.cache``, running ``profilers`` first if it lacks it.

    ``profilers`` are the ``profile_orb`` / ``profile_xfeat`` tools (already set up, so their
    networks load once per process); they write their matches into ``ctx.cache`` as they
    would inside the profiling agent, so every later candidate of the pair reuses them.

    Raises:
        tools.core.images.ImageLoadError: an image cannot be read.
    """
    source = (str(image0), str(image1), PROFILE_LONG_SIDE)
    if not _profile_ran(ctx.cache, source):
        args = ProfileInput(
            image0=str(image0),
            image1=str(image1),
            K0=np.asarray(K0, dtype=np.float64).tolist(),
            K1=np.asarray(K1, dtype=np.float64).tolist(),
        )
        images = pair_images(args, ctx)
        for tool in profilers:
            if CORRESPONDENCE_KEYS.get(tool.name.removeprefix("profile_")) in ctx.cache:
                continue
            tool.profile(images, ctx)
    return evidence_from_cache(ctx.cache)
