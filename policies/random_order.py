"""Random route planner: a uniformly random order per pair, seeded by the pair id.

The permutation depends only on ``(seed, pair_id, candidates)``, not on how many pairs were planned
before, so a random baseline is reproducible pair by pair (and in replays).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from policies.route import Route, RouteContext, route_from_scores


def pair_permutation(pair_id: str, n: int, seed: int = 0) -> np.ndarray:
    """A permutation of ``range(n)`` drawn from a generator seeded by ``seed`` and ``pair_id``."""
    digest = hashlib.sha256(f"{seed}:{pair_id}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    return rng.permutation(n)


class RandomPlanner:
    """Route = a seeded random permutation of the candidates for each pair."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def config(self) -> dict[str, Any]:
        return {"seed": self.seed}

    def order(self, pair_id: str, candidates: Sequence[str]) -> list[str]:
        return [candidates[i] for i in pair_permutation(pair_id, len(candidates), self.seed)]

    def plan(self, context: RouteContext) -> Route:
        route = self.order(context.pair_id, context.candidates)
        scores = {name: float(len(route) - i) for i, name in enumerate(route)}
        return route_from_scores(
            scores, context.candidates, f"random order (seed {self.seed}, per pair id)"
        )
