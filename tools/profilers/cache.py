"""Keys under which profiling tools share intermediate results in ``ToolContext.cache``.

The cache is run-scoped (one pair). Later tools, the estimators and the geometric verifier read
these entries instead of recomputing them; every key a profiler writes is listed here with the
type of its value, so a reader never has to guess.

==================================  ==========================================================
key                                 value
==================================  ==========================================================
``profile/images``                  :class:`tools.profilers.images.PairImages`: both images
                                    decoded ONCE at the profile resolution (640 px long side),
                                    with scaled K; every profiler reads them from here.
``profile/features``                ``dict[str, float]``: features published so far in this
                                    run (the summary tool reads them).
``correspondences/profile_orb``     :class:`tools.core.candidate.Correspondences`: ORB
                                    cross-check matches in ORIGINAL image pixels; ``scores``
                                    are ``1 - hamming / 256``; ``inliers`` is the
                                    essential-matrix RANSAC mask.
``correspondences/profile_xfeat``   :class:`~tools.core.candidate.Correspondences`: XFeat MNN
                                    matches (the ``xfeat`` estimator's network and settings at
                                    640 px) in ORIGINAL pixels; ``scores`` are descriptor cosine
                                    similarities; ``inliers`` is an OpenCV essential-matrix
                                    RANSAC mask (not the project's poselib solver: re-solve
                                    before using it as a pose).
``profile/xfeat_features``          :class:`tools.profilers.xfeat.XFeatFeatures`: per-image
                                    keypoints (profile pixels), scores and 64-D descriptors.
``profile/rotations``               ``dict[str, np.ndarray]``: matcher (``orb``, ``xfeat``) →
                                    3×3 ``cam1_from_cam0`` rotation recovered from its
                                    essential matrix.
==================================  ==========================================================

Correspondences follow the estimators' ``correspondences/<name>`` convention
(:func:`tools.estimators.tool.correspondences_key`), so a verifier that looks for any
correspondences in the run finds the profile's too.
"""

from __future__ import annotations

from typing import Any

IMAGES = "profile/images"
FEATURES = "profile/features"
ORB_CORRESPONDENCES = "correspondences/profile_orb"
XFEAT_CORRESPONDENCES = "correspondences/profile_xfeat"
XFEAT_FEATURES = "profile/xfeat_features"
ROTATIONS = "profile/rotations"

ALL_KEYS = (IMAGES, FEATURES, ORB_CORRESPONDENCES, XFEAT_CORRESPONDENCES, XFEAT_FEATURES, ROTATIONS)


def published_features(cache: dict[str, Any]) -> dict[str, float]:
    """The run's feature dict (created on first use), which each tool extends."""
    features: dict[str, float] = cache.setdefault(FEATURES, {})
    return features


def clear_profile_entries(cache: dict[str, Any]) -> None:
    """Drop every profile entry, e.g. before reusing one context for another pair."""
    for key in ALL_KEYS:
        cache.pop(key, None)
