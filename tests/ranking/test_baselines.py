"""Oracle, random, fixed order and the planner registry."""

from __future__ import annotations

from pathlib import Path

import pytest

from policies.fixed_order import FixedOrderPlanner
from policies.oracle import MissingGroundTruthError, OraclePlanner
from policies.random_order import RandomPlanner
from policies.registry import PLANNERS, create_planner, planner_names
from policies.route import RouteContext
from tests.ranking.conftest import planted, write_tables

CANDIDATES = ["sift", "xfeat", "akaze"]


def _context(pair_id: str, candidates: list[str] = CANDIDATES) -> RouteContext:
    return RouteContext(pair_id=pair_id, features={}, candidates=candidates)


def test_oracle_orders_by_true_error_and_refuses_pairs_without_truth() -> None:
    oracle = OraclePlanner({"p": {"sift": 12.0, "xfeat": 0.5, "akaze": 180.0}})
    route = oracle.plan(_context("p"))
    assert route.route == ["xfeat", "sift", "akaze"]
    with pytest.raises(MissingGroundTruthError, match="no ground-truth errors for pair 'q'"):
        oracle.plan(_context("q"))


def test_oracle_ranks_candidates_without_a_recorded_error_last() -> None:
    oracle = OraclePlanner({"p": {"sift": 180.0, "xfeat": 3.0}})
    route = oracle.plan(_context("p", ["orb_teblid", "sift", "xfeat"]))
    assert route.route == ["xfeat", "sift", "orb_teblid"]
    assert "orb_teblid" in route.reason


def test_oracle_from_candidate_tables(tmp_path: Path) -> None:
    data = planted(6, seed=3)
    write_tables(tmp_path, data)
    oracle = OraclePlanner.from_candidate_tables([tmp_path / "syn" / "candidates.parquet"])
    for p, pair in enumerate(data.pair_ids):
        best = CANDIDATES[int(data.errors[p].argmin())]
        assert oracle.plan(_context(pair)).route[0] == best


def test_random_is_seeded_per_pair_and_independent_of_call_order() -> None:
    a, b = RandomPlanner(seed=7), RandomPlanner(seed=7)
    first = [a.plan(_context(f"p{i}")).route for i in range(20)]
    second = [b.plan(_context(f"p{i}")).route for i in reversed(range(20))][::-1]
    assert first == second
    assert all(sorted(route) == sorted(CANDIDATES) for route in first)
    assert len({tuple(route) for route in first}) > 1  # not one fixed order
    other = [RandomPlanner(seed=8).plan(_context(f"p{i}")).route for i in range(20)]
    assert other != first


def test_registry_lists_the_planners_and_builds_them() -> None:
    # Other planners (the VLM ranker) register after these four.
    assert planner_names()[:4] == ["learned", "fixed", "random", "oracle"]
    assert "oracle" not in planner_names(include_evaluation_only=False)
    assert [spec.name for spec in PLANNERS if spec.evaluation_only] == ["oracle"]
    assert isinstance(create_planner("random", seed=3), RandomPlanner)
    fixed = create_planner("fixed", order=["xfeat", "sift"])
    assert isinstance(fixed, FixedOrderPlanner)
    assert fixed.plan(_context("p")).route == ["xfeat", "sift", "akaze"]
    with pytest.raises(ValueError, match="unknown route planner 'vlm2'"):
        create_planner("vlm2")
    with pytest.raises(ValueError, match="evaluation only"):
        create_planner("oracle")
    with pytest.raises(TypeError):
        create_planner("random", order=["sift"])  # an option it does not take is an error


def test_registry_fixed_defaults_to_the_shipped_training_win_rate_order() -> None:
    fixed = create_planner("fixed")
    learned = create_planner("learned")
    assert isinstance(fixed, FixedOrderPlanner)
    assert sorted(fixed.order) == sorted(learned.config()["estimators"])
