"""Labels, Rank-k, Oracle@k, NDCG and folds on hand-made tables with hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from poseagent.ranking.data import estimator_order
from poseagent.ranking.evaluate import route_scores, scene_folds
from poseagent.ranking.metrics import (
    auc,
    ndcg,
    oracle_at_k_errors,
    rank_k_errors,
    routes_from_scores,
    win_fractions,
)
from poseagent.ranking.train import relevance_labels
from tools.estimators.registry import DEFAULT_ESTIMATORS

# 3 pairs × 3 estimators; the route is the estimator order [0, 1, 2] for every pair.
ERRORS = np.array([[1.0, 5.0, 30.0], [20.0, 2.0, 8.0], [180.0, 180.0, 4.0]])
ROUTES = np.zeros((3, 3), dtype=np.int64) + np.arange(3)


def test_labels_are_n_minus_rank_with_ties_sharing_the_better_rank() -> None:
    assert relevance_labels(ERRORS).tolist() == [[2, 1, 0], [0, 2, 1], [1, 1, 2]]
    assert relevance_labels(np.array([[7.0, 7.0, 7.0]])).tolist() == [[2, 2, 2]]
    assert relevance_labels(np.array([[3.0, 1.0, 1.0, 9.0]])).tolist() == [[1, 3, 3, 0]]


def test_rank_k_is_the_kth_estimator_alone() -> None:
    assert rank_k_errors(ERRORS, ROUTES, 1).tolist() == [1.0, 20.0, 180.0]
    assert rank_k_errors(ERRORS, ROUTES, 2).tolist() == [5.0, 2.0, 180.0]
    assert rank_k_errors(ERRORS, ROUTES, 3).tolist() == [30.0, 8.0, 4.0]
    with pytest.raises(ValueError):
        rank_k_errors(ERRORS, ROUTES, 4)


def test_oracle_at_k_is_the_best_of_the_first_k() -> None:
    assert oracle_at_k_errors(ERRORS, ROUTES, 1).tolist() == [1.0, 20.0, 180.0]
    assert oracle_at_k_errors(ERRORS, ROUTES, 2).tolist() == [1.0, 2.0, 180.0]
    assert oracle_at_k_errors(ERRORS, ROUTES, 3).tolist() == [1.0, 2.0, 4.0]


def test_auc_of_rank_and_oracle_curves_by_hand() -> None:
    # Trapezoids under the recall curve through (0,0), (e_i, i/3), then flat to the threshold.
    assert auc(oracle_at_k_errors(ERRORS, ROUTES, 3))["auc@5"] == pytest.approx(2 / 3)
    assert auc(oracle_at_k_errors(ERRORS, ROUTES, 2))["auc@5"] == pytest.approx(8 / 15)
    assert auc(rank_k_errors(ERRORS, ROUTES, 1))["auc@5"] == pytest.approx(0.3)
    # Rank-2 errors [5, 2, 180]: an error equal to the threshold is not under it.
    assert auc(rank_k_errors(ERRORS, ROUTES, 2))["auc@5"] == pytest.approx((1 / 3 + 1) / 5)


def test_ndcg_by_hand() -> None:
    log3 = math.log2(3)
    pair1 = (3 / log3 + 1 / 2) / (3 + 1 / log3)  # gains [0, 3, 1] vs ideal [3, 1, 0]
    pair2 = (1 + 1 / log3 + 3 / 2) / (3 + 1 / log3 + 1 / 2)  # gains [1, 1, 3]
    value, counted = ndcg(route_scores(ROUTES), relevance_labels(ERRORS))
    assert counted == 3
    assert value == pytest.approx((1 + pair1 + pair2) / 3)
    perfect, _ = ndcg(-ERRORS, relevance_labels(ERRORS))
    assert perfect == pytest.approx(1.0)
    # A pair where every estimator ties carries no ranking signal: left out.
    assert ndcg(np.zeros((1, 3)), relevance_labels(np.full((1, 3), 180.0))) == (
        pytest.approx(float("nan"), nan_ok=True),
        0,
    )


def test_routes_from_scores_break_ties_by_estimator_order() -> None:
    assert routes_from_scores(np.array([[1.0, 3.0, 3.0]])).tolist() == [[1, 2, 0]]
    assert route_scores(np.array([[1, 2, 0]])).tolist() == [[1.0, 3.0, 2.0]]


def test_estimators_are_ordered_registry_first_then_alphabetically() -> None:
    default = list(DEFAULT_ESTIMATORS[:2])
    assert estimator_order({"zz_plugin", "aa_plugin", *default}) == [
        *default,
        "aa_plugin",
        "zz_plugin",
    ]


def test_win_fractions_split_ties() -> None:
    np.testing.assert_allclose(win_fractions(ERRORS), [1 / 3, 1 / 3, 1 / 3])
    np.testing.assert_allclose(win_fractions(np.array([[1.0, 1.0, 5.0]])), [0.5, 0.5, 0.0])


def test_scene_folds_keep_scenes_whole_and_balance_pairs() -> None:
    keys = ["a/x"] * 50 + ["b/y"] * 30 + ["b/z"] * 20 + ["c/w"] * 10 + ["d/v"] * 5
    folds = scene_folds(keys, 3)
    by_key = {
        key: {int(f) for k, f in zip(keys, folds, strict=True) if k == key} for key in set(keys)
    }
    assert all(len(f) == 1 for f in by_key.values())  # a scene never spans two folds
    assert sorted(np.bincount(folds).tolist()) == [30, 35, 50]
    assert scene_folds(["a/x", "a/x"], 5).tolist() == [0, 0]  # fewer scenes than folds
    assert (scene_folds(keys, 3) == folds).all()
