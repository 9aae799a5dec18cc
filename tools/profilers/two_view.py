"""Two-view geometry statistics of a match set: the ``*_`` geometry features of every matcher.

Given matches in profile pixels and the scaled intrinsics, fit a homography, a fundamental and an
essential matrix with (deterministic) OpenCV RANSAC and summarise how the models explain the
matches: inlier ratios, H/F ratio, planarity, the recovered rotation, a rotation-compensated
parallax (baseline heuristic), scale change and displacement. OpenCV is used rather than the
project's poselib solver on purpose: these are cheap descriptive statistics, not the pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tools.profilers.schema import MATCH_GEOMETRY_FIELDS

NAN = float("nan")


class GeometryConfig(BaseModel):
    """RANSAC settings of :func:`two_view_stats` (thresholds are in profile pixels, 640 px)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Inlier threshold of all three models, pixels at the profile resolution (homography
    # transfer error, epipolar distance); one value so that H/F inlier counts compare fairly.
    threshold_px: float = Field(2.0, gt=0)
    # RANSAC confidence; OpenCV's RANSAC stops adaptively once it is reached.
    confidence: float = Field(0.999, gt=0, lt=1)
    # Cap on RANSAC iterations, which bounds the worst-case profiling time of a bad pair.
    max_iterations: int = Field(2000, ge=10)
    # Fewer matches than this give NaN model statistics (8: the fundamental matrix's minimum).
    min_matches: int = Field(8, ge=8)
    # Point pairs sampled for the scale-change statistic.
    scale_pairs: int = Field(500, ge=10)
    # Point pairs closer than this (profile pixels, image 0) are skipped by the scale statistic:
    # their distance ratio is dominated by localisation noise.
    scale_min_distance_px: float = Field(16.0, gt=0)
    # Seed of the point-pair sampling (OpenCV's RANSAC is deterministic on its own).
    seed: int = Field(0, ge=0)


@dataclass(frozen=True)
class TwoViewStats:
    """:func:`two_view_stats` output.

    ``values``: :data:`~tools.profilers.schema.MATCH_GEOMETRY_FIELDS` name → value (NaN where not
    computable); ``inliers``: (N,) bool essential-matrix inlier mask (all False without a fit);
    ``R``/``t``: ``cam1_from_cam0`` rotation and unit translation from E, or None.
    """

    values: dict[str, float]
    inliers: np.ndarray
    R: np.ndarray | None
    t: np.ndarray | None


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (clipped for round-off)."""
    cosine = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cosine)))


def bearings(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixels → (N, 3) unit bearing vectors ``K^-1 [u, v, 1]``."""
    homogeneous = np.column_stack([points, np.ones(len(points))])
    rays = homogeneous @ np.linalg.inv(K).T
    norms: np.ndarray = np.linalg.norm(rays, axis=1, keepdims=True)
    return rays / norms


def best_rotation(f0: np.ndarray, f1: np.ndarray) -> np.ndarray:
    """The rotation R minimising ``sum ||f1 - R f0||^2`` (Kabsch / Wahba, via SVD)."""
    U, _, Vt = np.linalg.svd(f1.T @ f0)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R: np.ndarray = U @ D @ Vt
    return R


def residual_parallax_deg(f0: np.ndarray, f1: np.ndarray) -> float:
    """Median angle between ``R* f0`` and ``f1`` after the best-fit rotation R*, degrees.

    What a rotation cannot explain is parallax from translation: about 0 for a pure rotation or a
    very distant scene, growing with baseline / depth. A homogeneous measure across matchers.
    """
    if len(f0) < 3:
        return NAN
    R = best_rotation(f0, f1)
    cosines = np.clip(np.sum((f0 @ R.T) * f1, axis=1), -1.0, 1.0)
    return float(np.degrees(np.median(np.arccos(cosines))))


def _scale_change(points0: np.ndarray, points1: np.ndarray, config: GeometryConfig) -> float:
    """|log2| of the median ratio of distances between random inlier pairs in both images."""
    n = len(points0)
    if n < 4:
        return NAN
    rng = np.random.default_rng(config.seed)
    first = rng.integers(0, n, config.scale_pairs)
    second = rng.integers(0, n, config.scale_pairs)
    d0 = np.linalg.norm(points0[first] - points0[second], axis=1)
    d1 = np.linalg.norm(points1[first] - points1[second], axis=1)
    keep = (d0 >= config.scale_min_distance_px) & (d1 > 0)
    if keep.sum() < 10:
        return NAN
    return float(abs(np.log2(np.median(d1[keep] / d0[keep]))))


def _mask(mask: np.ndarray | None, n: int) -> np.ndarray:
    if mask is None:
        return np.zeros(n, dtype=bool)
    return np.asarray(mask).reshape(-1).astype(bool)


def two_view_stats(
    points0: np.ndarray,
    points1: np.ndarray,
    K0: np.ndarray,
    K1: np.ndarray,
    size0: tuple[int, int],
    config: GeometryConfig | None = None,
) -> TwoViewStats:
    """Model-fit statistics of matches between two views.

    Args:
        points0: (N, 2) profile pixels of image 0.
        points1: (N, 2) profile pixels of image 1 (same order).
        K0: 3×3 intrinsics of image 0 in profile pixels.
        K1: 3×3 intrinsics of image 1 in profile pixels.
        size0: (width, height) of image 0, for the displacement normalisation.
        config: RANSAC settings.

    Returns:
        :class:`TwoViewStats`; with fewer than ``config.min_matches`` matches every value but
        ``e_inliers`` (0) is NaN.
    """
    config = config or GeometryConfig()
    points0 = np.asarray(points0, dtype=np.float64).reshape(-1, 2)
    points1 = np.asarray(points1, dtype=np.float64).reshape(-1, 2)
    n = len(points0)
    values = dict.fromkeys(MATCH_GEOMETRY_FIELDS, NAN)
    values["e_inliers"] = 0.0
    no_fit = np.zeros(n, dtype=bool)
    if n < config.min_matches:
        return TwoViewStats(values, no_fit, None, None)

    _, h_mask = cv2.findHomography(points0, points1, cv2.RANSAC, config.threshold_px,
                                   maxIters=config.max_iterations, confidence=config.confidence)
    _, f_mask = cv2.findFundamentalMat(points0, points1, cv2.FM_RANSAC, config.threshold_px,
                                       config.confidence, config.max_iterations)
    h_inliers, f_inliers = _mask(h_mask, n), _mask(f_mask, n)

    # Normalised coordinates let two different cameras share one essential-matrix fit; the
    # pixel threshold becomes an angle through the mean focal length.
    f0, f1 = bearings(points0, K0), bearings(points1, K1)
    normalised0, normalised1 = f0[:, :2] / f0[:, 2:], f1[:, :2] / f1[:, 2:]
    focal = float(np.mean([K0[0, 0], K0[1, 1], K1[0, 0], K1[1, 1]]))
    E, e_mask = cv2.findEssentialMat(normalised0, normalised1, np.eye(3), cv2.RANSAC,
                                     config.confidence, config.threshold_px / focal,
                                     config.max_iterations)
    e_inliers = _mask(e_mask, n)
    R = t = None
    if E is not None and E.shape[0] >= 3 and e_inliers.sum() >= 5:
        # E may stack several solutions (3k × 3); the first is RANSAC's best.
        _, R, t, _ = cv2.recoverPose(E[:3], normalised0, normalised1, np.eye(3),
                                     mask=e_inliers.astype(np.uint8).reshape(-1, 1).copy())
        t = t.reshape(3) / max(float(np.linalg.norm(t)), 1e-12)
    else:
        e_inliers = no_fit

    n_h, n_f, n_e = int(h_inliers.sum()), int(f_inliers.sum()), int(e_inliers.sum())
    support = e_inliers if n_e >= 8 else np.ones(n, dtype=bool)
    values.update(
        h_inlier_ratio=n_h / n,
        f_inlier_ratio=n_f / n,
        e_inlier_ratio=n_e / n,
        e_inliers=float(n_e),
        hf_ratio=n_h / n_f if n_f else NAN,
        planarity=float((h_inliers & e_inliers).sum() / n_e) if n_e else NAN,
        rotation_deg=rotation_angle_deg(R) if R is not None else NAN,
        forward_motion=abs(float(t[2])) if t is not None else NAN,
        parallax_deg=residual_parallax_deg(f0[support], f1[support]),
        scale_change=_scale_change(points0[support], points1[support], config),
        disparity=float(np.median(np.linalg.norm(points1[support] - points0[support], axis=1))
                        / np.hypot(*size0)),
    )
    return TwoViewStats(values, e_inliers, R, t)
