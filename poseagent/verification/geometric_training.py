"""Training the geometric verifier: features of table candidates (optionally plus augmented
ones) → two XGBoost regressors on ``log(1 + e)``.

By default it trains on the table candidates plus one perturbed copy of each. The table rows
are what the verifier is judged on: a real estimator's pose with its own confidence signals. The
perturbed copies keep those signals but move the pose by up to 30° / 45°, so the model learns
that strong signals do not vouch for the pose: trained on table rows alone it predicted about 3°
for a pose rotated 45° away, because no real candidate with strong signals is that wrong.
Synthetic candidates around the ground truth (no estimator, NaN signals) are off by default:
with them, Verifier-only AUC@5 on the 1,807 development pairs fell from 0.627 to 0.621 and
Spearman from 0.86 to 0.80 (BENCHMARKS.md, "Geometric verifier: training candidates").
``synthetic_per_pair`` / ``perturbed_per_candidate`` set both, e.g. synthetic candidates when
there are no tables yet. The PVN keeps its own augmentation.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from tqdm import tqdm

from poseagent.verification.augment import AugmentConfig
from poseagent.verification.dataset import (
    TrainingCandidate,
    VerifierData,
    load_verifier_data,
    training_candidates,
)
from poseagent.verification.pair_cache import PairCache
from tools.core.dataset import Dataset
from tools.verifiers.features import FEATURE_NAMES, PreparedEvidence, candidate_features
from tools.verifiers.geometric import GeometricModel


class GeometricTrainConfig(BaseModel):
    """XGBoost and augmentation settings of the geometric verifier."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Boosting rounds and tree shape: 400 depth-6 trees fit ~100k rows in about a minute on
    # one core and stay < 2 MB per booster.
    n_estimators: int = Field(400, ge=1)
    max_depth: int = Field(6, ge=1)
    learning_rate: float = Field(0.05, gt=0)
    subsample: float = Field(0.8, gt=0, le=1)
    colsample_bytree: float = Field(0.8, gt=0, le=1)
    min_child_weight: float = Field(2.0, ge=0)
    # L1 on log(1 + e), the PVN's loss too: robust to the heavy tail of failed candidates.
    objective: str = "reg:absoluteerror"
    # Sample weights by candidate origin: real table rows are what the verifier is judged on.
    table_weight: float = Field(2.0, ge=0)
    perturbed_weight: float = Field(1.0, ge=0)
    synthetic_weight: float = Field(1.0, ge=0)
    # Extra candidates per pair (see AugmentConfig and the module docstring for the defaults).
    synthetic_per_pair: int = Field(0, ge=0)
    perturbed_per_candidate: int = Field(1, ge=0)
    seed: int = 0
    threads: int = Field(1, ge=1)

    def augment(self) -> AugmentConfig:
        return AugmentConfig(
            synthetic_per_pair=self.synthetic_per_pair,
            perturbed_per_candidate=self.perturbed_per_candidate,
        )

    def weight(self, kind: str) -> float:
        return {
            "table": self.table_weight,
            "perturbed": self.perturbed_weight,
            "synthetic": self.synthetic_weight,
        }[kind]


@dataclass
class FeatureSet:
    """Rows of features with labels: ``X`` (N, F), ``e_R``/``e_t`` (N,) degrees, ``kinds``,
    ``pair_keys`` (N,) and ``estimators`` (N,) for bookkeeping."""

    X: np.ndarray
    e_R: np.ndarray
    e_t: np.ndarray
    kinds: np.ndarray
    pair_keys: np.ndarray
    estimators: np.ndarray


def prepared_evidence(
    data: VerifierData, key: str, pair_cache: PairCache
) -> PreparedEvidence | None:
    """A pair's cached evidence, normalised with its intrinsics (None when not cached)."""
    record = data.pairs[key]
    evidence = pair_cache.load_evidence(record.dataset, record.pair.pair_id)
    if evidence is None:
        return None
    return PreparedEvidence.from_evidence(evidence, record.pair.K0_matrix, record.pair.K1_matrix)


def build_features(
    data: VerifierData,
    candidates: Sequence[TrainingCandidate],
    pair_cache: PairCache,
    *,
    progress: bool = False,
) -> tuple[FeatureSet, list[str]]:
    """Features of ``candidates``; pairs without cached evidence are left out and listed."""
    by_pair: dict[str, list[TrainingCandidate]] = {}
    for candidate in candidates:
        by_pair.setdefault(candidate.pair_key, []).append(candidate)
    rows, e_R, e_t, kinds, keys, estimators = [], [], [], [], [], []
    missing = []
    for key in tqdm(sorted(by_pair), desc="features", disable=not progress, unit="pair"):
        prepared = prepared_evidence(data, key, pair_cache)
        if prepared is None:
            missing.append(key)
            continue
        for c in by_pair[key]:
            rows.append(candidate_features(prepared, c.R, c.t, c.signals, c.peers))
            e_R.append(c.e_R)
            e_t.append(c.e_t)
            kinds.append(c.kind)
            keys.append(key)
            estimators.append(c.signals.estimator)
    X = np.array(rows, dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
    return FeatureSet(
        X,
        np.array(e_R),
        np.array(e_t),
        np.array(kinds, dtype=object),
        np.array(keys, dtype=object),
        np.array(estimators, dtype=object),
    ), missing


def fit_geometric(features: FeatureSet, config: GeometricTrainConfig) -> GeometricModel:
    """Two boosters on log(1 + e_R) and log(1 + e_t)."""
    import xgboost as xgb

    if len(features.X) == 0:
        raise ValueError(
            "no training rows: no pair has both cached evidence (poseagent verify cache) and "
            "working table candidates; without tables, add synthetic candidates "
            "(synthetic_per_pair, --synthetic-per-pair)"
        )
    weights = np.array([config.weight(kind) for kind in features.kinds])
    params: dict[str, Any] = {
        "objective": config.objective,
        "max_depth": config.max_depth,
        "eta": config.learning_rate,
        "subsample": config.subsample,
        "colsample_bytree": config.colsample_bytree,
        "min_child_weight": config.min_child_weight,
        "tree_method": "hist",
        "seed": config.seed,
        "nthread": config.threads,
    }
    boosters = []
    for target in (features.e_R, features.e_t):
        matrix = xgb.DMatrix(
            features.X.astype(np.float32),
            label=np.log1p(target),
            weight=weights,
            missing=np.nan,
            feature_names=list(FEATURE_NAMES),
        )
        boosters.append(xgb.train(params, matrix, num_boost_round=config.n_estimators))
    # inplace_predict on plain arrays must not insist on the training feature names.
    for booster in boosters:
        booster.feature_names = None
    digest = hashlib.sha256(b"".join(bytes(b.save_raw("ubj")) for b in boosters))
    meta = {"version": digest.hexdigest()[:12], "config": config.model_dump()}
    return GeometricModel(boosters[0], boosters[1], FEATURE_NAMES, meta)


def train_geometric(
    data: VerifierData,
    keys: Sequence[str],
    pair_cache: PairCache,
    config: GeometricTrainConfig | None = None,
    *,
    progress: bool = False,
) -> tuple[GeometricModel, dict[str, Any]]:
    """Train on the pairs ``keys`` (their table candidates plus any configured augmentation)."""
    config = config or GeometricTrainConfig()
    candidates = training_candidates(data, keys, config.augment(), config.seed)
    features, missing = build_features(data, candidates, pair_cache, progress=progress)
    model = fit_geometric(features, config)
    kinds, counts = np.unique(features.kinds.astype(str), return_counts=True)
    summary = {
        "pairs": len(set(features.pair_keys)),
        "pairs_without_evidence": len(missing),
        "rows": len(features.X),
        "rows_by_kind": {str(k): int(c) for k, c in zip(kinds, counts, strict=True)},
    }
    return model, summary


def train_and_save(
    datasets: Sequence[Dataset],
    tables: Path,
    cache_root: Path,
    out: Path,
    *,
    seed: int = 0,
    config: GeometricTrainConfig | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``poseagent verify train``: train on every pair of ``datasets`` and write ``out``."""
    config = (config or GeometricTrainConfig()).model_copy(update={"seed": seed})
    data = load_verifier_data(datasets, tables)
    model, summary = train_geometric(
        data, sorted(data.pairs), PairCache(cache_root), config, progress=progress
    )
    per_set: dict[str, int] = {}
    for key in data.table:
        per_set[data.pairs[key].dataset] = per_set.get(data.pairs[key].dataset, 0) + 1
    model.meta.update(
        training={
            **summary,
            "sets": sorted(d.name for d in datasets),
            "pairs_with_table_candidates": per_set,
        }
    )
    model.save(out)
    return {
        "model": str(out),
        "version": model.meta["version"],
        **summary,
        "pairs_with_table_candidates": per_set,
    }
