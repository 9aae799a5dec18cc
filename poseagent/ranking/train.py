"""Training the learned ranker exactly as DESIGN.md specifies.

``XGBRanker(objective="rank:ndcg", n_estimators=300, max_depth=6, learning_rate=0.05)``, seeded.
One row per (pair, estimator) = the pair's profile features (of the chosen group: ``scene``,
``geometry`` or ``all``, for the ablation) + a one-hot of the estimator; group = pair; rows sorted
pair-major because XGBoost needs each group contiguous. Label = ``N - rank`` with ``rank`` the
1-based position in ascending pose error and ties sharing the better rank (so all failures of a
pair share one label, and the best estimator gets ``N - 1``).

XGBoost's ``XGBRanker`` is its scikit-learn wrapper and needs scikit-learn, which is not a
dependency; :func:`train_ranker` calls the native ``xgboost.train`` with exactly the parameters
that wrapper would pass (``n_estimators`` → ``num_boost_round``, ``learning_rate`` → ``eta``,
``random_state`` → ``seed``, ``qid`` on the DMatrix), so the model is the same.

Determinism: the histogram method, a fixed seed for lambdarank's pair sampling and a fixed
thread count give the same model bytes for the same data (the tests check this).
"""

from __future__ import annotations

import hashlib
import subprocess
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xgboost as xgb

from policies.fixed_order import win_rate_order
from policies.learned_ranker import LearnedRanker, RankerMetadata, design_matrix
from poseagent.ranking.data import RankingData
from tools.profilers.schema import (
    FEATURE_SCHEMA_VERSION,
    FEATURES_BY_NAME,
    feature_names,
    schema_hash,
)


@dataclass(frozen=True)
class RankerConfig:
    """The ranker's hyperparameters (DESIGN.md's defaults) and the feature group it reads."""

    feature_group: str = "all"  # profile features read: "scene", "geometry" or "all" (ablation)
    n_estimators: int = 300  # boosting rounds (XGBRanker's n_estimators)
    max_depth: int = 6  # per tree
    learning_rate: float = 0.05  # shrinkage (eta)
    objective: str = "rank:ndcg"  # LambdaMART on NDCG, groups = pairs
    seed: int = 0  # lambdarank pair sampling; fixed so training is reproducible
    n_jobs: int = 1  # training threads (the build machines are shared)

    def booster_params(self) -> dict[str, Any]:
        """``xgboost.train`` parameters equal to ``XGBRanker(objective=..., max_depth=...,
        learning_rate=..., random_state=seed, n_jobs=...)`` (rounds go separately)."""
        return {
            "objective": self.objective,
            "max_depth": self.max_depth,
            "eta": self.learning_rate,
            "tree_method": "hist",
            "seed": self.seed,
            "nthread": self.n_jobs,
        }

    def hyperparameters(self) -> dict[str, Any]:
        """What the metadata records (the thread count does not change the model)."""
        params = {k: v for k, v in asdict(self).items() if k not in ("n_jobs", "feature_group")}
        return {**params, "tree_method": "hist"}


def relevance_labels(errors: np.ndarray) -> np.ndarray:
    """(P, N) int labels ``N - rank``; rank = 1 + count of strictly smaller errors in the pair.

    >>> relevance_labels(np.array([[3.0, 1.0, 180.0, 180.0]])).tolist()
    [[2, 3, 1, 1]]
    """
    errors = np.atleast_2d(np.asarray(errors, dtype=np.float64))
    n = errors.shape[1]
    rank = 1 + (errors[:, None, :] < errors[:, :, None]).sum(axis=2)
    return (n - rank).astype(np.int64)


def training_matrices(
    data: RankingData, names: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, y, qid): pair-major rows (every estimator of pair 0, then of pair 1, ...)."""
    n = len(data.estimators)
    X = design_matrix(data.columns(names), list(range(n)), n)
    y = relevance_labels(data.errors).reshape(-1)
    qid = np.repeat(np.arange(data.n_pairs, dtype=np.int64), n)
    return X, y, qid


def git_commit(root: Path | None = None) -> str:
    """``HEAD``'s commit (``+dirty`` with uncommitted changes), or ``unknown`` outside git."""
    cwd = root or Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=cwd,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def data_digest(data: RankingData) -> str:
    """SHA-256 (16 hex) of the training pairs, features and errors: same digest, same data."""
    h = hashlib.sha256()
    h.update("\n".join(data.scene_keys + data.pair_ids + data.estimators).encode())
    h.update(np.ascontiguousarray(data.features).tobytes())
    h.update(np.ascontiguousarray(data.errors).tobytes())
    return h.hexdigest()[:16]


def train_ranker(
    data: RankingData, config: RankerConfig | None = None, training: dict[str, Any] | None = None
) -> LearnedRanker:
    """Train on every pair of ``data``; ``training`` adds provenance to the metadata."""
    config = config or RankerConfig()
    if data.n_pairs < 2:
        raise ValueError(f"training a ranker needs at least 2 pairs, got {data.n_pairs}")
    names = feature_names(config.feature_group)
    X, y, qid = training_matrices(data, names)
    dtrain = xgb.DMatrix(X, label=y, qid=qid, missing=np.nan)
    booster = xgb.train(config.booster_params(), dtrain, num_boost_round=config.n_estimators)
    metadata = RankerMetadata(
        feature_schema_version=FEATURE_SCHEMA_VERSION,
        feature_schema_hash=schema_hash(),
        feature_group=config.feature_group,
        feature_names=names,
        estimators=list(data.estimators),
        hyperparameters=config.hyperparameters(),
        seed=config.seed,
        xgboost_version=xgb.__version__,
        fixed_order=win_rate_order(data.error_records()),
        training={
            "pairs": data.n_pairs,
            "pairs_per_set": dict(sorted(Counter(data.datasets).items())),
            "scenes": sorted(set(data.scene_keys)),
            "data_sha256": data_digest(data),
            "commit": git_commit(),
            "threads": config.n_jobs,
            **(training or {}),
        },
    )
    # Names make the saved model and its importances readable; inference passes numpy arrays.
    booster.feature_names = metadata.input_columns
    return LearnedRanker(booster, metadata)


def importance_by_group(
    ranker: LearnedRanker, importance_type: str = "total_gain"
) -> dict[str, float]:
    """Share of the model's total gain per feature group (plus ``estimator`` for the one-hot)."""
    scores = ranker.booster.get_score(importance_type=importance_type)
    columns = ranker.metadata.input_columns
    by_group: dict[str, float] = {}
    for key, value in scores.items():
        # Boosters without names report f0, f1, ...: map them back to the input columns.
        name = columns[int(key[1:])] if key.startswith("f") and key[1:].isdigit() else key
        group = FEATURES_BY_NAME[name].group if name in FEATURES_BY_NAME else "estimator"
        by_group[group] = by_group.get(group, 0.0) + float(np.sum(value))
    total = sum(by_group.values()) or 1.0
    return {g: v / total for g, v in sorted(by_group.items(), key=lambda kv: -kv[1])}
