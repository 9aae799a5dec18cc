"""The route-planner protocol: order the candidate estimators for one pair.

A route planner (the learned ranker, a fixed order, the oracle, a random order, a VLM) scores the
candidates from the pair's profile; sorting the scores gives the execution route. Its decision
(scores, route, and anything it dropped and why) becomes a recorded trace event.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from pydantic import BaseModel, ConfigDict, Field


class RouteContext(BaseModel):
    """What a route planner may look at: the pair's id, its profile features (None = missing)
    and the candidate estimators available on this machine, in registry order.

    ``images`` holds the pair's two image paths when the caller has them (a VLM ranker looks at
    them; profile-only planners ignore them); empty when unknown.
    """

    model_config = ConfigDict(frozen=True)

    pair_id: str
    features: dict[str, float | None] = Field(default_factory=dict)
    candidates: list[str]
    images: list[str] = Field(default_factory=list)


class Route(BaseModel):
    """A planner's answer: the estimators to try, best first, with the score of each.

    ``dropped`` maps estimators left out of the route to the reason (e.g. unknown to the model).
    ``details`` is extra JSON for the recorded ``rank`` decision (e.g. a VLM ranker's calls,
    validation errors and cost); empty for planners with nothing to add.
    """

    model_config = ConfigDict(frozen=True)

    route: list[str]
    scores: dict[str, float]
    dropped: dict[str, str] = Field(default_factory=dict)
    reason: str = ""
    details: dict[str, Any] = Field(default_factory=dict)


class RoutePlanner(Protocol):
    name: str

    def config(self) -> dict[str, Any]: ...

    def plan(self, context: RouteContext) -> Route: ...


def route_from_scores(
    scores: Mapping[str, float],
    candidates: Sequence[str],
    reason: str,
    dropped: Mapping[str, str] | None = None,
) -> Route:
    """Sort candidates by descending score; ties keep candidate (registry) order."""
    order = {name: index for index, name in enumerate(candidates)}
    route = sorted(scores, key=lambda name: (-scores[name], order.get(name, len(order))))
    return Route(
        route=route,
        scores={k: float(v) for k, v in scores.items()},
        dropped=dict(dropped or {}),
        reason=reason,
    )
