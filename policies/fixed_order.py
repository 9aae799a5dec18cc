"""Fixed-order route planner: the same order for every pair.

The default order comes from the training data: estimators sorted by their average win rate over
the training data sets, each data set weighted equally (see :func:`win_rate_order`).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from policies.route import Route, RouteContext, route_from_scores


def win_rate_order(errors: Iterable[tuple[str, str, str, float]]) -> list[str]:
    """Estimators by descending mean win rate; ``errors`` yields (dataset, pair, estimator, e).

    A pair's winner is the estimator with the smallest error (ties: each tied one wins a share);
    each data set's win rates are averaged with equal weight so a large set does not dominate.
    """
    by_pair: dict[tuple[str, str], dict[str, float]] = defaultdict(dict)
    for dataset, pair_id, estimator, error in errors:
        by_pair[(dataset, pair_id)][estimator] = error
    wins: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    pairs_per_set: dict[str, int] = defaultdict(int)
    estimators: set[str] = set()
    for (dataset, _), pair_errors in by_pair.items():
        best = min(pair_errors.values())
        winners = [name for name, e in pair_errors.items() if e == best]
        pairs_per_set[dataset] += 1
        estimators.update(pair_errors)
        for name in winners:
            wins[dataset][name] += 1.0 / len(winners)
    rate = {
        name: sum(wins[d][name] / pairs_per_set[d] for d in pairs_per_set) / len(pairs_per_set)
        for name in estimators
    }
    return sorted(rate, key=lambda name: (-rate[name], name))


class FixedOrderPlanner:
    """Always the same route: ``order`` first (those available), then the rest in given order."""

    name = "fixed_order"

    def __init__(self, order: Sequence[str]) -> None:
        if not order:
            raise ValueError("a fixed order needs at least one estimator")
        self.order = list(order)

    def config(self) -> dict[str, Any]:
        return {"order": self.order}

    def plan(self, context: RouteContext) -> Route:
        known = [name for name in self.order if name in context.candidates]
        unknown = [name for name in context.candidates if name not in self.order]
        route = known + unknown
        scores: Mapping[str, float] = {name: float(len(route) - i) for i, name in enumerate(route)}
        reason = "fixed order" + (f"; not in the order, ranked last: {unknown}" if unknown else "")
        return route_from_scores(scores, context.candidates, reason)
