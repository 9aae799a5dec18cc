"""Ranking data: the pairs of the profile and candidate tables, as arrays the ranker trains on.

A pair is usable when it has a profile row and a candidate row with ground truth for EVERY
estimator of the set being ranked (the tables may be partial while a build runs; a pair with a
missing estimator would bias both the labels and the Rank-k metrics). Pairs are ordered by data
set and pair id, so the result does not depend on the order the tables were built in.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from tools.estimators.registry import DEFAULT_ESTIMATORS
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names

PROFILES_FILE = "profiles.parquet"
CANDIDATES_FILE = "candidates.parquet"


class TableError(ValueError):
    """The tables cannot be used (missing, another feature schema, no usable pair)."""


@dataclass(frozen=True)
class RankingData:
    """``P`` pairs × ``N`` estimators: profiles (P, F), true pose errors (P, N), pair metadata.

    ``errors`` are ``max(e_R, e_t)`` in degrees with failures as 180 (DESIGN.md conventions).
    """

    datasets: list[str]
    scenes: list[str]
    pair_ids: list[str]
    feature_names: list[str]
    features: np.ndarray
    estimators: list[str]
    errors: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.pair_ids)
        if not (len(self.datasets) == len(self.scenes) == n):
            raise ValueError("datasets, scenes and pair_ids must have one entry per pair")
        if self.features.shape != (n, len(self.feature_names)):
            raise ValueError(
                f"features must be (P, F) = ({n}, {len(self.feature_names)}), "
                f"got {self.features.shape}"
            )
        if self.errors.shape != (n, len(self.estimators)):
            raise ValueError(
                f"errors must be (P, N) = ({n}, {len(self.estimators)}), got {self.errors.shape}"
            )
        if np.isnan(self.errors).any():
            raise ValueError("errors must not be NaN: count failures as 180 degrees")

    @property
    def n_pairs(self) -> int:
        return len(self.pair_ids)

    @property
    def scene_keys(self) -> list[str]:
        """``dataset/scene``: scene names are only unique within a data set."""
        return [f"{d}/{s}" for d, s in zip(self.datasets, self.scenes, strict=True)]

    @property
    def dataset_names(self) -> list[str]:
        return sorted(set(self.datasets))

    def columns(self, names: Sequence[str]) -> np.ndarray:
        """(P, len(names)) features in ``names`` order; a name the data lacks is all NaN."""
        index = {name: i for i, name in enumerate(self.feature_names)}
        out = np.full((self.n_pairs, len(names)), np.nan)
        for j, name in enumerate(names):
            if name in index:
                out[:, j] = self.features[:, index[name]]
        return out

    def take(self, indices: Sequence[int] | np.ndarray) -> RankingData:
        """The pairs at ``indices``, in that order."""
        idx = np.asarray(indices, dtype=np.int64)
        return RankingData(
            datasets=[self.datasets[i] for i in idx],
            scenes=[self.scenes[i] for i in idx],
            pair_ids=[self.pair_ids[i] for i in idx],
            feature_names=list(self.feature_names),
            features=self.features[idx],
            estimators=list(self.estimators),
            errors=self.errors[idx],
        )

    def error_records(self) -> Iterator[tuple[str, str, str, float]]:
        """(dataset, pair, estimator, error) records, the input of ``win_rate_order``."""
        for p in range(self.n_pairs):
            for n, name in enumerate(self.estimators):
                yield self.datasets[p], self.pair_ids[p], name, float(self.errors[p, n])


@dataclass
class SetCoverage:
    """How many pairs of one set each table has and how many the ranker can use."""

    dataset: str
    profile_pairs: int = 0
    candidate_pairs: int = 0
    complete_pairs: int = 0
    without_ground_truth: int = 0
    used_pairs: int = 0
    scenes: list[str] = field(default_factory=list)


def estimator_order(names: set[str]) -> list[str]:
    """Default estimators first in their registry order, any others alphabetically."""
    default = [name for name in DEFAULT_ESTIMATORS if name in names]
    return default + sorted(names - set(default))


def _read_profiles(path: Path) -> tuple[dict[str, int], list[str], np.ndarray]:
    """(pair → row, scenes, (rows, F) features in schema order) of a profile table."""
    table = pq.read_table(path)
    versions = set(table.column("schema_version").to_pylist()) if table.num_rows else set()
    if versions - {FEATURE_SCHEMA_VERSION}:
        raise TableError(
            f"{path} holds feature schema version(s) {sorted(versions)}, this code "
            f"has v{FEATURE_SCHEMA_VERSION}: rebuild it with `poseagent profile`"
        )
    names = feature_names("all")
    features = np.full((table.num_rows, len(names)), np.nan)
    for j, name in enumerate(names):
        if name in table.column_names:
            column = table.column(name).to_numpy(zero_copy_only=False)
            features[:, j] = np.asarray(column, dtype=np.float64)
    pairs = table.column("pair_id").to_pylist()
    return {pair: i for i, pair in enumerate(pairs)}, table.column("scene").to_pylist(), features


def _read_candidates(path: Path) -> dict[str, dict[str, float | None]]:
    """pair → estimator → e_max (None without ground truth)."""
    table = pq.read_table(path, columns=["pair_id", "estimator", "e_max"])
    out: dict[str, dict[str, float | None]] = {}
    for pair, name, error in zip(
        table.column("pair_id").to_pylist(),
        table.column("estimator").to_pylist(),
        table.column("e_max").to_pylist(),
        strict=True,
    ):
        value = None if error is None or math.isnan(error) else float(error)
        out.setdefault(pair, {})[name] = value
    return out


def table_sets(root: Path) -> list[str]:
    """Set folders under ``root`` that hold both tables, sorted."""
    return sorted(
        p.name
        for p in Path(root).iterdir()
        if (p / PROFILES_FILE).is_file() and (p / CANDIDATES_FILE).is_file()
    )


def load_tables(
    root: str | Path, sets: Sequence[str] | None = None, estimators: Sequence[str] | None = None
) -> tuple[RankingData, list[SetCoverage]]:
    """Read ``root/<set>/{profiles,candidates}.parquet`` into one :class:`RankingData`.

    ``estimators``: the estimators to rank (default: those present in every set's candidate
    table). Returns the data and each set's coverage.
    """
    root = Path(root)
    if not root.is_dir():
        raise TableError(f"no tables folder at {root}")
    names = list(sets) if sets else table_sets(root)
    if not names:
        raise TableError(f"no set under {root} has both {PROFILES_FILE} and {CANDIDATES_FILE}")
    read: dict[
        str, tuple[tuple[dict[str, int], list[str], np.ndarray], dict[str, dict[str, float | None]]]
    ] = {}
    for name in names:
        folder = root / name
        for file in (PROFILES_FILE, CANDIDATES_FILE):
            if not (folder / file).is_file():
                raise TableError(f"{folder / file} does not exist")
        read[name] = (
            _read_profiles(folder / PROFILES_FILE),
            _read_candidates(folder / CANDIDATES_FILE),
        )
    if estimators is None:
        present = [
            {e for row in cands.values() for e in row} for _, cands in read.values() if cands
        ]
        if not present:
            raise TableError(f"the candidate tables under {root} are empty")
        ranked = estimator_order(set.intersection(*present))
    else:
        ranked = list(estimators)
    if not ranked:
        raise TableError("no estimator is present in every set's candidate table")
    datasets: list[str] = []
    scenes: list[str] = []
    pair_ids: list[str] = []
    rows: list[np.ndarray] = []
    errors: list[list[float]] = []
    coverage: list[SetCoverage] = []
    for name in names:
        (profile_index, profile_scenes, features), cands = read[name]
        cov = SetCoverage(
            dataset=name, profile_pairs=len(profile_index), candidate_pairs=len(cands)
        )
        used_scenes: set[str] = set()
        for pair in sorted(cands):
            by_estimator = cands[pair]
            if not all(e in by_estimator for e in ranked):
                continue
            cov.complete_pairs += 1
            values = [by_estimator[e] for e in ranked]
            if any(v is None for v in values):
                cov.without_ground_truth += 1
                continue
            if pair not in profile_index:
                continue
            i = profile_index[pair]
            datasets.append(name)
            scenes.append(profile_scenes[i])
            pair_ids.append(pair)
            rows.append(features[i])
            errors.append([float(v) for v in values if v is not None])
            used_scenes.add(profile_scenes[i])
        cov.used_pairs = sum(1 for d in datasets if d == name)
        cov.scenes = sorted(used_scenes)
        coverage.append(cov)
    if not pair_ids:
        raise TableError(
            f"no pair under {root} has a profile and ground-truth candidates for all of {ranked}"
        )
    data = RankingData(
        datasets=datasets,
        scenes=scenes,
        pair_ids=pair_ids,
        feature_names=feature_names("all"),
        features=np.vstack(rows),
        estimators=ranked,
        errors=np.asarray(errors, dtype=np.float64),
    )
    return data, coverage
