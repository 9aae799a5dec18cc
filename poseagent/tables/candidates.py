"""The candidate table: one row per (pair, estimator) with pose, confidence signals, per-stage
runtime and, when the pair has ground truth, the errors. Everything downstream (ranking,
verification, evaluation, policy sweeps) reads this instead of re-running estimators.
"""

from __future__ import annotations

import hashlib
import signal
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from poseagent.tables.journal import Key, Row
from tools.core.candidate import PoseCandidate
from tools.core.metrics import FAILURE_ERROR_DEG, pose_errors
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose

STAGES = ("load", "extract", "match", "solve")

CANDIDATE_SCHEMA = pa.schema(
    [
        ("dataset", pa.string()),
        ("scene", pa.string()),
        ("pair_id", pa.string()),
        ("estimator", pa.string()),
        ("config_hash", pa.string()),
        ("status", pa.string()),
        ("message", pa.string()),
        ("R", pa.list_(pa.float64(), 9)),
        ("t", pa.list_(pa.float64(), 3)),
        ("num_keypoints0", pa.int64()),
        ("num_keypoints1", pa.int64()),
        ("num_matches", pa.int64()),
        ("num_inliers", pa.int64()),
        ("inlier_ratio", pa.float64()),
        ("mean_match_score", pa.float64()),
        *[(f"runtime_{stage}_s", pa.float64()) for stage in STAGES],
        ("total_s", pa.float64()),
        ("e_R", pa.float64()),
        ("e_t", pa.float64()),
        ("e_max", pa.float64()),
    ]
)
"""The one definition of the candidate table's columns. ``R`` is row-major ``cam1_from_cam0``;
``e_*`` are degrees (180 for a failure, null without ground truth)."""

TIMING_COLUMNS = tuple(name for name in CANDIDATE_SCHEMA.names if name.endswith("_s"))


class EstimatorTimeout(Exception):
    pass


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`EstimatorTimeout` in the main thread after ``seconds`` (SIGALRM).

    Works inside worker processes because each runs its tasks on its main thread; a native call
    is interrupted as soon as it returns to Python.
    """
    if not seconds:
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise EstimatorTimeout(f"exceeded {seconds:.0f} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def candidate_row(dataset: str, pair: ImagePair, candidate: PoseCandidate, config_hash: str) -> Row:
    """Flatten a candidate (and its errors against the ground truth, if any) into a table row."""
    pose = candidate.cam1_from_cam0 if candidate.ok else None
    row: Row = {
        "dataset": dataset,
        "scene": pair.scene,
        "pair_id": pair.pair_id,
        "estimator": candidate.estimator,
        "config_hash": config_hash,
        "status": candidate.status,
        "message": candidate.message,
        "R": None if pose is None else np.asarray(pose.R).reshape(9).tolist(),
        "t": None if pose is None else list(pose.t),
        "num_keypoints0": candidate.num_keypoints0,
        "num_keypoints1": candidate.num_keypoints1,
        "num_matches": candidate.num_matches,
        "num_inliers": candidate.num_inliers,
        "inlier_ratio": candidate.inlier_ratio,
        "mean_match_score": candidate.mean_match_score,
        **{f"runtime_{stage}_s": candidate.runtime_s.get(stage) for stage in STAGES},
        "total_s": candidate.total_s,
        "e_R": None,
        "e_t": None,
        "e_max": None,
    }
    if pair.cam1_from_cam0 is not None:
        e_R, e_t = pose_errors(pose, pair.cam1_from_cam0)
        row.update(e_R=e_R, e_t=e_t, e_max=max(e_R, e_t))
    return row


def row_pose(row: Row) -> RelativePose | None:
    """The ``cam1_from_cam0`` stored in a row, or None for a failure."""
    if row.get("R") is None:
        return None
    return RelativePose.from_Rt(np.asarray(row["R"], dtype=float).reshape(3, 3), row["t"])


def row_error(row: Row) -> float:
    value = row.get("e_max")
    return FAILURE_ERROR_DEG if value is None or np.isnan(value) else float(value)


@dataclass
class CandidateJob:
    """Runs each named estimator on a pair, with a per-estimator time limit."""

    dataset: str
    estimators: Sequence[str]
    time_limit_s: float | None = 120.0
    key_columns: tuple[str, ...] = ("pair_id", "estimator")
    schema: pa.Schema = field(default=CANDIDATE_SCHEMA)
    _loaded: dict[str, Any] = field(default_factory=dict, repr=False)

    def expected_keys(self, pair: ImagePair) -> list[Key]:
        return [(pair.pair_id, name) for name in self.estimators]

    def sort_key(self, row: Row) -> tuple[Any, ...]:
        order = {name: index for index, name in enumerate(self.estimators)}
        return (row["pair_id"], order.get(row["estimator"], len(order)), row["estimator"])

    def setup(self) -> None:
        from tools.estimators.registry import create_estimator

        for name in self.estimators:
            estimator = create_estimator(name)
            if estimator.availability().available:
                estimator.setup()
            self._loaded[name] = estimator

    def config_hash(self, name: str) -> str:
        config = self._loaded[name].config.model_dump_json()
        return hashlib.sha256(config.encode()).hexdigest()[:12]

    def run(self, pair: ImagePair) -> list[Row]:
        if not self._loaded:
            self.setup()
        rows = []
        for name in self.estimators:
            estimator = self._loaded[name]
            start = time.perf_counter()
            try:
                with time_limit(self.time_limit_s):
                    candidate = estimator.estimate_pair(pair).candidate
            except EstimatorTimeout as e:
                candidate = PoseCandidate(
                    estimator=name,
                    status="timeout",
                    message=str(e),
                    total_s=time.perf_counter() - start,
                )
            except Exception as e:  # a bug in one estimator must not abort a multi-hour build
                candidate = PoseCandidate(
                    estimator=name,
                    status="failed",
                    message=f"{type(e).__name__}: {e}",
                    total_s=time.perf_counter() - start,
                )
            rows.append(candidate_row(self.dataset, pair, candidate, self.config_hash(name)))
        return rows
