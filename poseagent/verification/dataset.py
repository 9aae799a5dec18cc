"""Training and evaluation data for the verifiers: pairs, their table candidates, augmentation.

A verifier learns from candidates whose true errors are known: the candidate table's rows (one
per pair and estimator, errors against the ground truth) plus augmented ones
(:mod:`poseagent.verification.augment`). Pairs are grouped by ``dataset/scene`` so folds and
validation splits are scene-disjoint.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from poseagent.verification.augment import (
    AugmentConfig,
    CandidateKind,
    pair_rng,
    perturbed_candidates,
    synthetic_candidates,
    synthetic_peers,
)
from tools.core.dataset import Dataset
from tools.core.pair import ImagePair
from tools.verifiers.features import CandidateSignals

CANDIDATES_FILE = "candidates.parquet"


@dataclass(frozen=True)
class PairRecord:
    """One pair with ground truth: where it comes from and its calibration.

    ``R_gt``/``t_gt``: the true ``cam1_from_cam0``; ``group``: ``dataset/scene``, the unit of
    scene-disjoint splits.
    """

    dataset: str
    pair: ImagePair
    R_gt: np.ndarray
    t_gt: np.ndarray

    @property
    def key(self) -> str:
        return f"{self.dataset}/{self.pair.pair_id}"

    @property
    def group(self) -> str:
        return f"{self.dataset}/{self.pair.scene}"


@dataclass(frozen=True)
class TableCandidate:
    """One candidate-table row: the pose (None for a failure), signals and true errors."""

    estimator: str
    status: str
    R: np.ndarray | None
    t: np.ndarray | None
    signals: CandidateSignals
    e_R: float
    e_t: float

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.R is not None and self.t is not None

    @property
    def e_max(self) -> float:
        return max(self.e_R, self.e_t)


@dataclass(frozen=True)
class TrainingCandidate:
    """A candidate a verifier trains on: pose, provenance, signals and exact errors."""

    pair_key: str
    R: np.ndarray
    t: np.ndarray
    kind: CandidateKind
    signals: CandidateSignals
    e_R: float
    e_t: float
    peers: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
    """Other candidates of the pair this one is compared with (the peer features)."""


MAX_SYNTHETIC_PEERS = 8


def _random_peers(
    pool: Sequence[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator
) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """A random subset (any size, possibly empty) of ``pool``: in a run, a candidate is
    verified after however many estimators the route has executed before it."""
    k = int(rng.integers(0, len(pool) + 1))
    chosen: list[int] = rng.choice(len(pool), size=k, replace=False).tolist() if k else []
    return tuple(pool[i] for i in chosen)


@dataclass
class VerifierData:
    """Pairs with ground truth and their table candidates (possibly none yet)."""

    pairs: dict[str, PairRecord] = field(default_factory=dict)
    table: dict[str, list[TableCandidate]] = field(default_factory=dict)

    def groups(self) -> dict[str, list[str]]:
        """``dataset/scene`` → pair keys (sorted, so splits are repeatable)."""
        groups: dict[str, list[str]] = {}
        for key in sorted(self.pairs):
            groups.setdefault(self.pairs[key].group, []).append(key)
        return groups

    def subset(self, keys: Iterable[str]) -> VerifierData:
        wanted = set(keys)
        return VerifierData(
            {k: v for k, v in self.pairs.items() if k in wanted},
            {k: v for k, v in self.table.items() if k in wanted},
        )


def _optional_float(value: object) -> float | None:
    if value is None:
        return None
    number = float(value)  # type: ignore[arg-type]
    return number if math.isfinite(number) else None


def _journal_rows(path: Path) -> list[dict[str, Any]]:
    """Rows of a table build's journal, read WITHOUT touching the file (a build may be
    appending to it): a torn last line is skipped, a key seen twice keeps its first row."""
    rows = []
    for line in path.read_bytes().split(b"\n"):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def read_candidate_rows(path: Path) -> list[dict[str, Any]]:
    """A set's candidate rows: the Parquet table plus rows its build journal holds beyond it
    (tables are exported every few pairs while a build runs), keyed by (pair, estimator)."""
    rows: list[dict[str, Any]] = []
    if path.is_file():
        rows = pq.read_table(path).to_pylist()
    journal = path.with_suffix(".journal.jsonl")
    if journal.is_file():
        rows += _journal_rows(journal)
    unique: dict[tuple[str, str], dict[str, Any]] = {}
    for row in rows:
        unique.setdefault((str(row["pair_id"]), str(row["estimator"])), row)
    return list(unique.values())


def read_candidate_table(path: Path) -> dict[str, list[TableCandidate]]:
    """``pair_id`` → candidates of one set's table (rows without ground truth are skipped).

    A pair is kept only with the estimators every kept pair has: while a build runs, the
    newest pair may have only some of its rows, and a pair must be compared on one set."""
    rows = read_candidate_rows(path)
    out: dict[str, list[TableCandidate]] = {}
    for row in sorted(rows, key=lambda r: (str(r["pair_id"]), str(r["estimator"]))):
        if row.get("e_R") is None or row.get("e_t") is None:
            continue
        ok = row.get("status") == "ok" and row.get("R") is not None
        signals = CandidateSignals(
            estimator=str(row["estimator"]),
            num_matches=row.get("num_matches"),
            num_inliers=row.get("num_inliers"),
            inlier_ratio=_optional_float(row.get("inlier_ratio")),
            mean_match_score=_optional_float(row.get("mean_match_score")),
        )
        out.setdefault(str(row["pair_id"]), []).append(
            TableCandidate(
                estimator=str(row["estimator"]),
                status=str(row["status"]),
                R=np.asarray(row["R"], dtype=np.float64).reshape(3, 3) if ok else None,
                t=np.asarray(row["t"], dtype=np.float64) if ok else None,
                signals=signals,
                e_R=float(row["e_R"]),
                e_t=float(row["e_t"]),
            )
        )
    if not out:
        return out
    counts = [len(candidates) for candidates in out.values()]
    full = max(set(counts), key=lambda c: (counts.count(c), c))
    return {pair: candidates for pair, candidates in out.items() if len(candidates) == full}


def load_verifier_data(datasets: Sequence[Dataset], tables: Path | None) -> VerifierData:
    """Every ground-truth pair of ``datasets`` and, where ``tables/<set>/candidates.parquet``
    exists, its candidates. A table that cannot be read (being rewritten) counts as absent."""
    data = VerifierData()
    for dataset in datasets:
        table: dict[str, list[TableCandidate]] = {}
        path = tables / dataset.name / CANDIDATES_FILE if tables is not None else None
        if path is not None and (path.is_file() or path.with_suffix(".journal.jsonl").is_file()):
            try:
                table = read_candidate_table(path)
            except (OSError, ValueError):
                table = {}
        for pair in dataset.pairs:
            if pair.cam1_from_cam0 is None:
                continue
            record = PairRecord(
                dataset.name, pair, pair.cam1_from_cam0.rotation, pair.cam1_from_cam0.translation
            )
            data.pairs[record.key] = record
            if pair.pair_id in table:
                data.table[record.key] = table[pair.pair_id]
    return data


SYNTHETIC_SIGNALS = CandidateSignals(estimator="")
"""A synthetic candidate came from no estimator: its signals are unknown (NaN features)."""


def training_candidates(
    data: VerifierData,
    keys: Iterable[str],
    config: AugmentConfig | None = None,
    seed: int = 0,
    *,
    include_table: bool = True,
) -> list[TrainingCandidate]:
    """Table candidates (working ones) plus their perturbations plus synthetic candidates, for
    the pairs ``keys``; the augmentation of each pair depends only on the pair and ``seed``."""
    config = config or AugmentConfig()
    out: list[TrainingCandidate] = []
    for key in sorted(keys):
        record = data.pairs[key]
        rng = pair_rng(key, seed)
        rows = [r for r in data.table.get(key, []) if r.ok] if include_table else []
        poses = [(r.R, r.t) for r in rows if r.R is not None and r.t is not None]
        for index, row in enumerate(rows):
            assert row.R is not None and row.t is not None
            others = poses[:index] + poses[index + 1 :]
            out.append(
                TrainingCandidate(
                    key,
                    row.R,
                    row.t,
                    "table",
                    row.signals,
                    row.e_R,
                    row.e_t,
                    _random_peers(others, rng),
                )
            )
            for c in perturbed_candidates(
                row.R, row.t, record.R_gt, record.t_gt, config.perturbed_per_candidate, rng, config
            ):
                out.append(
                    TrainingCandidate(
                        key,
                        c.R,
                        c.t,
                        c.kind,
                        row.signals,
                        c.e_R,
                        c.e_t,
                        _random_peers(others, rng),
                    )
                )
        for c in synthetic_candidates(
            record.R_gt, record.t_gt, config.synthetic_per_pair, rng, config
        ):
            # The pair's real candidates are the most faithful peers; without any, stand-ins.
            count = int(rng.integers(0, MAX_SYNTHETIC_PEERS + 1))
            peers = (
                _random_peers(poses, rng)
                if poses
                else tuple(synthetic_peers(record.R_gt, record.t_gt, count, rng))
            )
            out.append(
                TrainingCandidate(key, c.R, c.t, c.kind, SYNTHETIC_SIGNALS, c.e_R, c.e_t, peers)
            )
    return out


def evaluation_candidates(data: VerifierData, keys: Iterable[str]) -> list[TrainingCandidate]:
    """The working table candidates of ``keys``, each with ALL the pair's other candidates as
    peers: Verifier-only selection has run every estimator before choosing."""
    out = []
    for key in sorted(keys):
        rows = [r for r in data.table.get(key, []) if r.ok]
        poses = [(r.R, r.t) for r in rows if r.R is not None and r.t is not None]
        for index, row in enumerate(rows):
            assert row.R is not None and row.t is not None
            peers = tuple(poses[:index] + poses[index + 1 :])
            out.append(
                TrainingCandidate(key, row.R, row.t, "table", row.signals, row.e_R, row.e_t, peers)
            )
    return out
