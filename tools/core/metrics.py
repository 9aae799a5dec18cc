"""Pose error metrics exactly as DESIGN.md defines them.

- rotation error: angle of ``R_est^T R_gt`` in degrees;
- translation error: angle between ``t_est`` and ``t_gt`` in degrees, folded as ``min(a, 180 - a)``
  because the sign of t is ambiguous for essential-matrix methods;
- pose error: ``max(e_R, e_t)``; a failed estimate counts as 180°;
- AUC@τ: area under the recall-vs-error curve up to τ, integrated exactly over sorted errors
  (the SuperGlue/LoFTR/LightGlue protocol), in [0, 1];
- mAA@10°: mean over τ = 1..10° of the fraction of pairs with error < τ.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tools.core.pose import RelativePose

FAILURE_ERROR_DEG = 180.0
AUC_THRESHOLDS_DEG = (5.0, 10.0, 20.0)


def rotation_error_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Geodesic angle between two rotations, degrees in [0, 180]."""
    cos = (np.trace(np.asarray(R_est).T @ np.asarray(R_gt)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def translation_error_deg(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """Angle between translation directions, folded to [0, 90] for the sign ambiguity.

    A zero-length estimate has no direction: it scores 90°, the worst folded angle. A zero-length
    ground truth (pure rotation) makes the direction undefined: it scores 0°, so such pairs are
    judged on rotation alone (the convention of the LightGlue evaluation for ``t_gt ≈ 0``).
    """
    t_est = np.asarray(t_est, dtype=np.float64).reshape(3)
    t_gt = np.asarray(t_gt, dtype=np.float64).reshape(3)
    n_est, n_gt = np.linalg.norm(t_est), np.linalg.norm(t_gt)
    if n_gt < 1e-12:
        return 0.0
    if n_est < 1e-12:
        return 90.0
    cos = float(np.dot(t_est, t_gt) / (n_est * n_gt))
    angle = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return min(angle, 180.0 - angle)


def pose_errors(estimate: RelativePose | None, truth: RelativePose) -> tuple[float, float]:
    """(e_R, e_t) in degrees; a missing estimate is (180, 180)."""
    if estimate is None:
        return FAILURE_ERROR_DEG, FAILURE_ERROR_DEG
    return (
        rotation_error_deg(estimate.rotation, truth.rotation),
        translation_error_deg(estimate.translation, truth.translation),
    )


def pose_error(estimate: RelativePose | None, truth: RelativePose) -> float:
    """``max(e_R, e_t)``; 180° for a failure."""
    return max(pose_errors(estimate, truth))


def pose_auc(errors: Sequence[float] | np.ndarray, thresholds: Sequence[float]) -> list[float]:
    """Exact area under the cumulative error curve up to each threshold, normalised to [0, 1]."""
    errors = np.sort(np.asarray(errors, dtype=np.float64))
    if errors.size == 0:
        raise ValueError("pose_auc needs at least one error")
    if np.any(np.isnan(errors)):
        raise ValueError("pose_auc got NaN errors; count failures as 180 degrees instead")
    recall = np.arange(1, errors.size + 1) / errors.size
    errors = np.concatenate([[0.0], errors])
    recall = np.concatenate([[0.0], recall])
    aucs = []
    for threshold in thresholds:
        last = int(np.searchsorted(errors, threshold))
        r = np.concatenate([recall[:last], [recall[last - 1]]])
        e = np.concatenate([errors[:last], [threshold]])
        aucs.append(float(np.trapezoid(r, x=e) / threshold))
    return aucs


def mean_average_accuracy(errors: Sequence[float] | np.ndarray, max_threshold: int = 10) -> float:
    """mAA@max_threshold: mean over τ = 1..max_threshold degrees of the fraction with error < τ."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.size == 0:
        raise ValueError("mean_average_accuracy needs at least one error")
    thresholds = np.arange(1, max_threshold + 1, dtype=np.float64)
    return float(np.mean([(errors < t).mean() for t in thresholds]))


def summarize_errors(errors: Sequence[float] | np.ndarray) -> dict[str, float]:
    """AUC@5/10/20, mAA@10 and the median, as one flat record for tables."""
    errors = np.asarray(errors, dtype=np.float64)
    auc5, auc10, auc20 = pose_auc(errors, AUC_THRESHOLDS_DEG)
    return {
        "auc@5": auc5,
        "auc@10": auc10,
        "auc@20": auc20,
        "maa@10": mean_average_accuracy(errors),
        "median_error": float(np.median(errors)),
        "n": float(errors.size),
    }
