"""Oracle route planner: ground-truth best first. For evaluation only.

It orders the candidates by their true pose error on the pair, looked up from a candidate table
(or any mapping ``pair_id → estimator → error``). It is the upper bound of every ranker, never a
planner for real use: a pair without ground truth is refused with :class:`MissingGroundTruthError`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from policies.route import Route, RouteContext, route_from_scores
from tools.core.metrics import FAILURE_ERROR_DEG


class MissingGroundTruthError(LookupError):
    """The oracle was asked for a pair whose true errors it does not have."""


class OraclePlanner:
    """Route = candidates by ascending true error (ties keep candidate order).

    ``errors``: ``pair_id → estimator → pose error`` in degrees (failures as 180). A candidate
    with no recorded error on a known pair is ranked last and named in the route's reason.
    """

    name = "oracle"

    def __init__(self, errors: Mapping[str, Mapping[str, float]], *, source: str = "") -> None:
        self.errors = {pair: dict(by_estimator) for pair, by_estimator in errors.items()}
        self.source = source

    @classmethod
    def from_candidate_tables(cls, paths: Iterable[str | Path]) -> OraclePlanner:
        """Build the lookup from candidate-table Parquet files (rows without ground truth, i.e.
        ``e_max`` null, are left out, so such pairs are refused).

        Pair ids must be unique across the tables: the route context carries no data-set name.
        """
        errors: dict[str, dict[str, float]] = {}
        owner: dict[str, str] = {}
        names = []
        for path in paths:
            names.append(str(path))
            table = pq.read_table(path, columns=["dataset", "pair_id", "estimator", "e_max"])
            for row in table.to_pylist():
                if row["e_max"] is None or math.isnan(row["e_max"]):
                    continue
                pair, dataset = row["pair_id"], row["dataset"]
                if owner.setdefault(pair, dataset) != dataset:
                    raise ValueError(
                        f"pair id {pair!r} is in both {owner[pair]!r} and "
                        f"{dataset!r}: the oracle's lookup would be ambiguous"
                    )
                errors.setdefault(pair, {})[row["estimator"]] = float(row["e_max"])
        return cls(errors, source=", ".join(names))

    def config(self) -> dict[str, Any]:
        return {"pairs_with_ground_truth": len(self.errors), "source": self.source}

    def plan(self, context: RouteContext) -> Route:
        truth = self.errors.get(context.pair_id)
        if truth is None:
            raise MissingGroundTruthError(
                f"oracle: no ground-truth errors for pair {context.pair_id!r}; the oracle is an "
                "evaluation baseline and needs the pair in its candidate table"
            )
        known = [name for name in context.candidates if name in truth]
        unknown = [name for name in context.candidates if name not in truth]
        # Score = negated error, so the descending sort is the ascending-error route.
        scores = {name: -float(truth[name]) for name in known}
        # Candidates without a recorded error go after every failure (-180) in candidate order.
        scores.update({name: -FAILURE_ERROR_DEG - 1.0 for name in unknown})
        reason = "oracle: ascending true pose error (evaluation only)"
        if unknown:
            reason += f"; no recorded error, ranked last: {unknown}"
        return route_from_scores(scores, context.candidates, reason)
