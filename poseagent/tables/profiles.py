"""The profile table: one row per pair with every profile feature, keyed by ``pair_id``.

Columns are generated from the feature schema (one float64 column a feature, NaN where not
computable), followed by per-tool timings and the tools' statuses, so the ranker and the
feature-ablation read profiles without recomputing them. Built with the generic resumable
:func:`poseagent.tables.builder.build_table`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import pyarrow as pa

from poseagent.tables.journal import Key, Row
from tools.core.pair import ImagePair
from tools.profilers.registry import PROFILERS
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names

TIMED_STEPS = ("load", *PROFILERS, "total")


def timing_column(step: str) -> str:
    """Column holding the seconds a step (``load``, a tool name, ``total``) took."""
    return f"time_{step}_s"


def profile_schema(groups: str = "all") -> pa.Schema:
    """The profile table's Arrow schema for the features of ``groups``."""
    return pa.schema(
        [
            ("dataset", pa.string()),
            ("scene", pa.string()),
            ("pair_id", pa.string()),
            ("schema_version", pa.int64()),
            *[(name, pa.float64()) for name in feature_names(groups)],
            *[(timing_column(step), pa.float64()) for step in TIMED_STEPS],
            # JSON objects: tool → status, and tool (or "load") → reason for non-ok statuses.
            ("tool_status", pa.string()),
            ("reasons", pa.string()),
        ]
    )


PROFILE_SCHEMA = profile_schema()
"""Columns of a full (``all`` groups) profile table."""


@dataclass
class ProfileJob:
    """Profiles each pair (a :class:`~poseagent.tables.builder.PairJob`)."""

    dataset: str
    groups: str = "all"
    key_columns: tuple[str, ...] = ("pair_id",)
    schema: pa.Schema = field(default=PROFILE_SCHEMA)
    _agent: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.groups != "all":
            self.schema = profile_schema(self.groups)

    def expected_keys(self, pair: ImagePair) -> list[Key]:
        return [(pair.pair_id,)]

    def sort_key(self, row: Row) -> tuple[Any, ...]:
        return (row["pair_id"],)

    def setup(self) -> None:
        from agents.profiling_agent import ProfilingAgent  # deferred: loads torch and XFeat

        if self._agent is None:
            self._agent = ProfilingAgent(groups=self.groups)
            self._agent.setup()

    def run(self, pair: ImagePair) -> list[Row]:
        self.setup()
        profile = self._agent.profile_pair(pair)
        row: Row = {
            "dataset": self.dataset,
            "scene": pair.scene,
            "pair_id": pair.pair_id,
            "schema_version": FEATURE_SCHEMA_VERSION,
            **profile.features,
            **{timing_column(step): profile.timings_s.get(step) for step in TIMED_STEPS},
            "tool_status": json.dumps(profile.status),
            "reasons": json.dumps(profile.reasons),
        }
        return [row]
