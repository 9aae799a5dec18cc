"""Evaluation of the route planners from the cached tables (no estimator is re-run).

Protocol (scene-disjoint, as DESIGN.md requires):

- **Grouped K-fold over scene keys** (``dataset/scene``). Several sets hold a single scene (KITTI,
  both TUM sequences), so a fixed train/test split would leave whole sets without test pairs.
  Instead the scene keys are dealt into K folds (largest scene first, each to the fold with the
  fewest pairs so far: deterministic and balanced) and each fold's pairs are scored by a ranker
  trained on the other folds. Every pair thus gets an *out-of-fold* prediction from a model that
  never saw its scene; a single-scene set is predicted by a model that never saw that set at all.
  The fixed-order baseline's order is likewise the win-rate order of the other folds.
- **A fixed scene-disjoint train/val/test split** (:func:`tools.core.dataset.scene_split` over the
  same scene keys) for the validation numbers of the shipped model's configuration.

Per set and pooled (all pairs together): Rank-k and Oracle@k AUC@5/10/20 for k = 1..N (see
:mod:`poseagent.ranking.metrics` for the definitions) of the learned ranker, the fixed order, a
seeded random order and the oracle; every standalone estimator; NDCG@N; the feature-group
ablation (scene / geometry / all); the win fraction of each estimator; the learned model's gain
share per feature group.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from policies.fixed_order import win_rate_order
from policies.random_order import pair_permutation
from poseagent.ranking.data import RankingData, SetCoverage
from poseagent.ranking.metrics import (
    auc,
    ndcg,
    oracle_at_k_errors,
    rank_k_errors,
    routes_from_scores,
    win_fractions,
)
from poseagent.ranking.train import (
    RankerConfig,
    importance_by_group,
    relevance_labels,
    train_ranker,
)
from tools.core.dataset import scene_split

POOLED = "pooled"
STRATEGIES = ("learned", "fixed", "random", "oracle")


@dataclass(frozen=True)
class EvalConfig:
    """The protocol's knobs; ``ranker`` is the shipped model's configuration (group ``all``)."""

    folds: int = 5  # grouped K-fold over dataset/scene keys (fewer scenes: one fold each)
    groups: tuple[str, ...] = ("scene", "geometry", "all")  # the feature-group ablation
    ranker: RankerConfig = field(default_factory=RankerConfig)  # hyperparameters, threads
    random_seed: int = 0  # the random planner's seed
    split_seed: int = 0  # scene_split's seed for the fixed train/val/test split
    split_fractions: tuple[float, float, float] = (0.6, 0.2, 0.2)  # of scene keys


def scene_folds(scene_keys: Sequence[str], n_folds: int) -> np.ndarray:
    """(P,) fold of each pair: whole scenes per fold, balanced by pair count, deterministic.

    With fewer scenes than ``n_folds`` each scene is its own fold.
    """
    counts = Counter(scene_keys)
    n_folds = max(1, min(n_folds, len(counts)))
    load = [0] * n_folds
    fold_of: dict[str, int] = {}
    for key in sorted(counts, key=lambda k: (-counts[k], k)):
        target = min(range(n_folds), key=lambda f: (load[f], f))
        fold_of[key] = target
        load[target] += counts[key]
    return np.array([fold_of[key] for key in scene_keys], dtype=np.int64)


def out_of_fold_scores(data: RankingData, folds: np.ndarray, config: RankerConfig) -> np.ndarray:
    """(P, N) scores, each pair's from a ranker trained on the other folds."""
    if np.unique(folds).size < 2:
        raise ValueError(
            "out-of-fold scoring needs at least 2 folds (--folds 2 or more) over at least 2 "
            f"scenes; got {np.unique(folds).size} fold(s)"
        )
    scores = np.zeros_like(data.errors)
    for fold in np.unique(folds):
        test = np.flatnonzero(folds == fold)
        train = np.flatnonzero(folds != fold)
        if train.size < 2:
            raise ValueError("grouped K-fold needs at least two scenes with data")
        ranker = train_ranker(data.take(train), config)
        scores[test] = ranker.score_profiles(data.columns(ranker.metadata.feature_names)[test])
    return scores


def order_routes(order: Sequence[str], estimators: Sequence[str], n_pairs: int) -> np.ndarray:
    """(P, N) the same route for every pair."""
    index = {name: i for i, name in enumerate(estimators)}
    return np.tile(np.array([index[name] for name in order], dtype=np.int64), (n_pairs, 1))


def out_of_fold_fixed_routes(data: RankingData, folds: np.ndarray) -> np.ndarray:
    """(P, N) each fold's pairs routed by the win-rate order of the other folds."""
    routes = np.zeros(data.errors.shape, dtype=np.int64)
    for fold in np.unique(folds):
        test = np.flatnonzero(folds == fold)
        order = win_rate_order(data.take(np.flatnonzero(folds != fold)).error_records())
        routes[test] = order_routes(order, data.estimators, test.size)
    return routes


def random_routes(data: RankingData, seed: int) -> np.ndarray:
    """(P, N) the :class:`~policies.random_order.RandomPlanner` route of every pair."""
    n = len(data.estimators)
    return np.stack([pair_permutation(pair, n, seed) for pair in data.pair_ids])


def oracle_routes(data: RankingData) -> np.ndarray:
    """(P, N) ascending true error (ties keep estimator order)."""
    return np.argsort(data.errors, axis=1, kind="stable")


def route_scores(routes: np.ndarray) -> np.ndarray:
    """Scores that sort to ``routes`` (N for the first, 1 for the last), for NDCG."""
    n = routes.shape[1]
    scores = np.zeros(routes.shape, dtype=np.float64)
    np.put_along_axis(scores, routes, np.arange(n, 0, -1, dtype=np.float64)[None, :], axis=1)
    return scores


def strategy_metrics(errors: np.ndarray, routes: np.ndarray) -> dict[str, Any]:
    """Rank-k and Oracle@k AUCs for k = 1..N and NDCG@N of one planner's routes."""
    n = errors.shape[1]
    score, counted = ndcg(route_scores(routes), relevance_labels(errors))
    return {
        "rank_k": [auc(rank_k_errors(errors, routes, k)) for k in range(1, n + 1)],
        "oracle_at_k": [auc(oracle_at_k_errors(errors, routes, k)) for k in range(1, n + 1)],
        "ndcg": score,
        "ndcg_pairs": counted,
    }


def subsets(data: RankingData) -> dict[str, np.ndarray]:
    """Pair indices of each set and of all pairs (``pooled``)."""
    out = {name: np.flatnonzero(np.array(data.datasets) == name) for name in data.dataset_names}
    out[POOLED] = np.arange(data.n_pairs)
    return out


def set_metrics(
    data: RankingData, routes: dict[str, np.ndarray], index: np.ndarray
) -> dict[str, Any]:
    """Every planner's metrics, the standalone estimators and the win fractions on ``index``."""
    errors = data.errors[index]
    standalone = {name: auc(errors[:, n]) for n, name in enumerate(data.estimators)}
    best = max(
        data.estimators, key=lambda name: (standalone[name]["auc@5"], standalone[name]["auc@10"])
    )
    return {
        "pairs": int(index.size),
        "scenes": len({data.scene_keys[i] for i in index}),
        "standalone": standalone,
        "best_standalone": best,
        "win_fraction": dict(zip(data.estimators, win_fractions(errors).tolist(), strict=True)),
        "strategies": {name: strategy_metrics(errors, r[index]) for name, r in routes.items()},
    }


def ablation(
    data: RankingData,
    folds: np.ndarray,
    config: EvalConfig,
    all_scores: np.ndarray | None,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """Out-of-fold Rank-1 / Oracle@2 AUC and NDCG per feature group, per set and pooled."""
    out: dict[str, Any] = {}
    for group in config.groups:
        if group == config.ranker.feature_group and all_scores is not None:
            scores = all_scores
        else:
            log(f"ablation: out-of-fold ranker on '{group}' features")
            scores = out_of_fold_scores(data, folds, replace(config.ranker, feature_group=group))
        routes = routes_from_scores(scores)
        labels = relevance_labels(data.errors)
        top = min(2, len(data.estimators))
        out[group] = {}
        for name, index in subsets(data).items():
            errors = data.errors[index]
            value, counted = ndcg(scores[index], labels[index])
            out[group][name] = {
                "rank_1": auc(rank_k_errors(errors, routes[index], 1)),
                "oracle_at_2": auc(oracle_at_k_errors(errors, routes[index], top)),
                "ndcg": value,
                "ndcg_pairs": counted,
            }
    return out


def fixed_split(data: RankingData, config: EvalConfig) -> dict[str, Any]:
    """Train on the ``train`` scenes of :func:`scene_split`; metrics on ``val`` and ``test``."""
    split_of = scene_split(data.scene_keys, config.split_fractions, config.split_seed)
    split = np.array([split_of[key] for key in data.scene_keys])
    train = np.flatnonzero(split == "train")
    result: dict[str, Any] = {
        "scenes": {
            s: sorted({k for k, v in split_of.items() if v == s}) for s in ("train", "val", "test")
        },
        "pairs": {s: int((split == s).sum()) for s in ("train", "val", "test")},
    }
    if train.size < 2:
        result["note"] = "fewer than two training pairs: no split evaluation"
        return result
    train_data = data.take(train)
    ranker = train_ranker(train_data, config.ranker)
    order = ranker.metadata.fixed_order
    train_auc = {name: auc(train_data.errors[:, n]) for n, name in enumerate(data.estimators)}
    best_on_train = max(data.estimators, key=lambda name: train_auc[name]["auc@5"])
    result["best_standalone_on_train"] = best_on_train
    result["fixed_order"] = order
    for part in ("val", "test"):
        index = np.flatnonzero(split == part)
        if index.size == 0:
            result[part] = None
            continue
        sub = data.take(index)
        scores = ranker.score_profiles(sub.columns(ranker.metadata.feature_names))
        routes = {
            "learned": routes_from_scores(scores),
            "fixed": order_routes(order, data.estimators, index.size),
        }
        b = data.estimators.index(best_on_train)
        top = min(2, len(data.estimators))
        per_set: dict[str, Any] = {}
        for name, sub_index in subsets(sub).items():
            errors = sub.errors[sub_index]
            per_set[name] = {
                "pairs": int(sub_index.size),
                "learned_rank_1": auc(rank_k_errors(errors, routes["learned"][sub_index], 1)),
                "learned_oracle_at_2": auc(
                    oracle_at_k_errors(errors, routes["learned"][sub_index], top)
                ),
                "fixed_rank_1": auc(rank_k_errors(errors, routes["fixed"][sub_index], 1)),
                "best_standalone_on_train": auc(errors[:, b]),
                "oracle_at_n": auc(errors.min(axis=1)),
                "ndcg": ndcg(scores[sub_index], relevance_labels(errors))[0],
            }
        result[part] = per_set
    return result


def evaluate(
    data: RankingData,
    coverage: Sequence[SetCoverage] = (),
    config: EvalConfig | None = None,
    log: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """The whole evaluation as one JSON-ready dict (see the module docstring)."""
    config = config or EvalConfig()
    folds = scene_folds(data.scene_keys, config.folds)
    log(
        f"{data.n_pairs} pairs, {len(set(data.scene_keys))} scenes, "
        f"{len(np.unique(folds))} folds; out-of-fold learned ranker"
    )
    scores = out_of_fold_scores(data, folds, config.ranker)
    routes = {
        "learned": routes_from_scores(scores),
        "fixed": out_of_fold_fixed_routes(data, folds),
        "random": random_routes(data, config.random_seed),
        "oracle": oracle_routes(data),
    }
    results: dict[str, Any] = {
        "estimators": list(data.estimators),
        "config": asdict(config),
        "coverage": [asdict(c) for c in coverage],
        "folds": {
            key: int(f) for key, f in sorted(zip(data.scene_keys, folds.tolist(), strict=True))
        },
        "sets": {name: set_metrics(data, routes, index) for name, index in subsets(data).items()},
    }
    results["ablation"] = ablation(data, folds, config, scores, log)
    log("feature importance: ranker on all pairs")
    results["importance"] = importance_by_group(train_ranker(data, config.ranker))
    log("fixed scene-disjoint split")
    results["split"] = fixed_split(data, config)
    return results
