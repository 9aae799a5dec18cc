"""Two-view geometry statistics of a match set: the ``*_`` geometry features of every matcher.

Given matches in profile pixels and the scaled intrinsics, fit a homography, a fundamental and an
essential matrix with (deterministic) OpenCV USAC and summarise how the models explain the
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

HOMOGRAPHY_THRESHOLD_SCALE = float(np.sqrt(2 * 5.99 / 3.84))
"""H's transfer error carries the noise of both images in 2 dimensions, the epipolar (Sampson)
distance in 1: at equal noise, a 95% inlier test needs a threshold sqrt(2 χ²₂ / χ²₁) ≈ 1.77 times
larger for H than for F and E, or the H/F ratio of a perfect plane falls well below 1."""


class GeometryConfig(BaseModel):
    """RANSAC settings of :func:`two_view_stats` (thresholds are in profile pixels, 640 px)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Inlier threshold, pixels at the profile resolution, of the epipolar (Sampson) distance of
    # F and E; H's transfer error uses it times HOMOGRAPHY_THRESHOLD_SCALE.
    threshold_px: float = Field(2.0, gt=0)
    # RANSAC confidence; OpenCV's USAC stops adaptively once it is reached.
    confidence: float = Field(0.999, gt=0, lt=1)
    # Cap on RANSAC iterations, which bounds the worst-case profiling time of a bad pair.
    max_iterations: int = Field(1000, ge=10)
    # Fewer matches than this give NaN model statistics (8: the fundamental matrix's minimum).
    min_matches: int = Field(8, ge=8)
    # Point pairs sampled for the scale-change statistic.
    scale_pairs: int = Field(500, ge=10)
    # Point pairs closer than this (profile pixels, image 0) are skipped by the scale statistic:
    # their distance ratio is dominated by localisation noise.
    scale_min_distance_px: float = Field(16.0, gt=0)
    # A pure rotation replaces E's pose when it explains at least this fraction of E's inliers.
    rotation_only_support: float = Field(0.9, gt=0)
    # Matches the models are fitted on (a seeded random sample beyond this): RANSAC time grows
    # with the match count, and 1000 matches pin the models down as well as 4000.
    max_matches: int = Field(1000, ge=8)
    # Seed of the match and point-pair sampling (OpenCV's USAC is deterministic on its own).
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


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) angles between rows of two (N, 3) unit-vector arrays, degrees."""
    angles: np.ndarray = np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))
    return angles


def residual_parallax_deg(f0: np.ndarray, f1: np.ndarray) -> float:
    """Median angle between ``R* f0`` and ``f1`` after the best-fit rotation R*, degrees.

    What a rotation cannot explain is parallax from translation: about 0 for a pure rotation or a
    very distant scene, growing with baseline / depth. A homogeneous measure across matchers.
    """
    if len(f0) < 3:
        return NAN
    R = best_rotation(f0, f1)
    return float(np.median(_angles_deg(f0 @ R.T, f1)))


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


def homography_errors(H: np.ndarray, points0: np.ndarray, points1: np.ndarray) -> np.ndarray:
    """(N,) transfer errors ``||points1 - H(points0)||`` in pixels (inf behind the plane)."""
    projected = np.column_stack([points0, np.ones(len(points0))]) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        errors = np.linalg.norm(projected[:, :2] / projected[:, 2:] - points1, axis=1)
    result: np.ndarray = np.where(np.isfinite(errors), errors, np.inf)
    return result


def sampson_errors(F: np.ndarray, points0: np.ndarray, points1: np.ndarray) -> np.ndarray:
    """(N,) square roots of the Sampson distance of ``x1^T F x0 = 0`` (epipolar distance)."""
    x0 = np.column_stack([points0, np.ones(len(points0))])
    x1 = np.column_stack([points1, np.ones(len(points1))])
    Fx0, Ftx1 = x0 @ F.T, x1 @ F
    numerator = np.sum(x1 * Fx0, axis=1) ** 2
    denominator = Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        errors = np.sqrt(numerator / denominator)
    result: np.ndarray = np.where(np.isfinite(errors), errors, np.inf)
    return result


def _first_model(model: np.ndarray | None) -> np.ndarray | None:
    # OpenCV may stack several 3×3 solutions (7-point F, 5-point E); the first is RANSAC's best.
    if model is None or model.shape[0] < 3 or not np.all(np.isfinite(model[:3])):
        return None
    return np.asarray(model[:3], dtype=np.float64)


def two_view_stats(
    points0: np.ndarray,
    points1: np.ndarray,
    K0: np.ndarray,
    K1: np.ndarray,
    size0: tuple[int, int],
    config: GeometryConfig | None = None,
) -> TwoViewStats:
    """Model-fit statistics of matches between two views.

    The models are fitted with OpenCV's USAC (deterministic, seeded internally) on at most
    ``config.max_matches`` matches sampled with ``config.seed``, then every match is scored
    against them with one error definition per model (transfer error for H, Sampson distance for
    F and E), so the inlier counts of H, F and E compare fairly and cover all matches.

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

    sample = np.arange(n)
    if n > config.max_matches:
        sample = np.sort(
            np.random.default_rng(config.seed).choice(n, config.max_matches, replace=False)
        )
    # Normalised coordinates let two different cameras share one essential-matrix fit; the
    # pixel threshold becomes an angle through the mean focal length.
    f0, f1 = bearings(points0, K0), bearings(points1, K1)
    normalised0, normalised1 = f0[:, :2] / f0[:, 2:], f1[:, :2] / f1[:, 2:]
    focal = float(np.mean([K0[0, 0], K0[1, 1], K1[0, 0], K1[1, 1]]))
    threshold, method = config.threshold_px, cv2.USAC_DEFAULT
    h_threshold = threshold * HOMOGRAPHY_THRESHOLD_SCALE
    H, _ = cv2.findHomography(
        points0[sample],
        points1[sample],
        method,
        h_threshold,
        maxIters=config.max_iterations,
        confidence=config.confidence,
    )
    F, _ = cv2.findFundamentalMat(
        points0[sample],
        points1[sample],
        method,
        threshold,
        config.confidence,
        config.max_iterations,
    )
    E, _ = cv2.findEssentialMat(
        normalised0[sample],
        normalised1[sample],
        np.eye(3),
        method,
        config.confidence,
        threshold / focal,
        config.max_iterations,
    )
    H_model, F_model, E_model = _first_model(H), _first_model(F), _first_model(E)
    h_inliers = (
        no_fit if H_model is None else homography_errors(H_model, points0, points1) < h_threshold
    )
    f_inliers = no_fit if F_model is None else sampson_errors(F_model, points0, points1) < threshold
    e_inliers = (
        no_fit
        if E_model is None
        else sampson_errors(E_model, normalised0, normalised1) < threshold / focal
    )
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    if E_model is not None and e_inliers.sum() >= 5:
        _, R_pose, t_pose, _ = cv2.recoverPose(
            E_model, normalised0[e_inliers], normalised1[e_inliers], np.eye(3)
        )
        R = np.asarray(R_pose, dtype=np.float64)
        t = np.asarray(t_pose, dtype=np.float64).reshape(3)
        t /= max(float(np.linalg.norm(t)), 1e-12)
    else:
        e_inliers = no_fit
    # Without translation E is ill-posed (every t fits, recoverPose returns an arbitrary
    # rotation, up to 180° for identical images). When a pure rotation explains the matches as
    # well as E does, take the rotation from it and leave the translation undefined.
    if h_inliers.sum() >= config.min_matches:
        R_rotation = best_rotation(f0[h_inliers], f1[h_inliers])
        rotation_inliers = _angles_deg(f0 @ R_rotation.T, f1) < np.degrees(h_threshold / focal)
        if rotation_inliers.sum() >= max(
            config.min_matches, config.rotation_only_support * e_inliers.sum()
        ):
            R, t = R_rotation, None
            e_inliers = e_inliers | rotation_inliers

    n_h, n_f, n_e = int(h_inliers.sum()), int(f_inliers.sum()), int(e_inliers.sum())
    support = e_inliers if n_e >= config.min_matches else np.ones(n, dtype=bool)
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
        disparity=float(
            np.median(np.linalg.norm(points1[support] - points0[support], axis=1))
            / np.hypot(*size0)
        ),
    )
    return TwoViewStats(values, e_inliers, R, t)
