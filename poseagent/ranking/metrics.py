"""Route metrics on a cached candidate table: Rank-k, Oracle@k, NDCG, win fractions.

Definitions (for ``P`` pairs, ``N`` estimators, a route = an order of the N estimators per pair):

- **Rank-k**: the pose error of the estimator at position ``k`` of the route, alone (Rank-1 is
  "run the ranker's first choice"). A good ranker gives a falling Rank-k curve.
- **Oracle@k**: the smallest true pose error among the first ``k`` estimators of the route,
  i.e. what a perfect verifier achieves with budget ``k``. Oracle@1 = Rank-1 and Oracle@N is the
  per-pair best of all N estimators (the same for every route): the upper bound.

DESIGN.md lists Rank-2, Oracle@2 and Oracle@N side by side; these definitions keep them three
different numbers. AUC@5/10/20 of each error list uses :func:`tools.core.metrics.pose_auc`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tools.core.metrics import AUC_THRESHOLDS_DEG, pose_auc


def routes_from_scores(scores: np.ndarray) -> np.ndarray:
    """(P, N) estimator indices by descending score; ties keep estimator order."""
    return np.argsort(-np.asarray(scores, dtype=np.float64), axis=1, kind="stable")


def ordered_errors(errors: np.ndarray, routes: np.ndarray) -> np.ndarray:
    """(P, N) true errors in route order: column ``k - 1`` is the route's k-th estimator."""
    return np.take_along_axis(np.asarray(errors, dtype=np.float64), routes, axis=1)


def rank_k_errors(errors: np.ndarray, routes: np.ndarray, k: int) -> np.ndarray:
    """(P,) error of the route's k-th estimator (k is 1-based)."""
    _check_k(errors, k)
    return ordered_errors(errors, routes)[:, k - 1]


def oracle_at_k_errors(errors: np.ndarray, routes: np.ndarray, k: int) -> np.ndarray:
    """(P,) best true error among the route's first k estimators (k is 1-based)."""
    _check_k(errors, k)
    return ordered_errors(errors, routes)[:, :k].min(axis=1)


def _check_k(errors: np.ndarray, k: int) -> None:
    if not 1 <= k <= np.asarray(errors).shape[1]:
        raise ValueError(f"k must be in 1..{np.asarray(errors).shape[1]}, got {k}")


def auc(errors: np.ndarray, thresholds: Sequence[float] = AUC_THRESHOLDS_DEG) -> dict[str, float]:
    """``{"auc@5": ..., "auc@10": ..., "auc@20": ...}`` of an error list."""
    values = pose_auc(np.asarray(errors, dtype=np.float64), thresholds)
    return {f"auc@{t:g}": v for t, v in zip(thresholds, values, strict=True)}


def ndcg(scores: np.ndarray, labels: np.ndarray, k: int | None = None) -> tuple[float, int]:
    """Mean NDCG@k over pairs with the exponential gain ``2^label - 1`` (XGBoost's default).

    Pairs whose labels are all equal (e.g. every estimator failed) carry no ranking signal and
    are left out; returns (mean NDCG, pairs counted). Ties in the scores keep estimator order,
    as in :func:`routes_from_scores`.
    """
    labels = np.asarray(labels, dtype=np.float64)
    n = labels.shape[1]
    k = n if k is None else min(k, n)
    discount = 1.0 / np.log2(np.arange(2, k + 2))
    gains = 2.0**labels - 1.0
    got = np.take_along_axis(gains, routes_from_scores(scores), axis=1)[:, :k] @ discount
    ideal = -np.sort(-gains, axis=1)[:, :k] @ discount
    informative = labels.max(axis=1) > labels.min(axis=1)
    if not informative.any():
        return float("nan"), 0
    return float(np.mean(got[informative] / ideal[informative])), int(informative.sum())


def win_fractions(errors: np.ndarray) -> np.ndarray:
    """(N,) fraction of pairs each estimator wins (ties split the pair evenly)."""
    errors = np.asarray(errors, dtype=np.float64)
    best = errors == errors.min(axis=1, keepdims=True)
    return (best / best.sum(axis=1, keepdims=True)).mean(axis=0)
