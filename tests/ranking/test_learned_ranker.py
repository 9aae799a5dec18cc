"""The learned ranker: learns a planted rule, one-hot/grouping, unseen estimators, schemas,
determinism, persistence, the shipped model and its decision in the agent loop."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agentkit.messages import Message
from agents.orchestrator import PoseAgentPlanner
from policies.learned_ranker import (
    FeatureSchemaError,
    LearnedRanker,
    design_matrix,
    resolve_model_paths,
)
from policies.route import RouteContext
from poseagent.ranking.data import RankingData
from poseagent.ranking.train import importance_by_group, train_ranker, training_matrices
from tests.ranking.conftest import ESTIMATORS, FAST, RULE_FEATURE, SAMPLE_PROFILE
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names


@pytest.fixture(scope="module")
def ranker(train_data: RankingData) -> LearnedRanker:
    return train_ranker(train_data, FAST)


def _context(value: float | None, candidates: list[str] = ESTIMATORS) -> RouteContext:
    return RouteContext(pair_id="p", features={RULE_FEATURE: value}, candidates=candidates)


def test_learns_the_planted_rule_on_held_out_pairs(
    ranker: LearnedRanker, test_data: RankingData
) -> None:
    scores = ranker.score_profiles(test_data.columns(ranker.metadata.feature_names))
    top1 = scores.argmax(axis=1)
    accuracy = float(np.mean(top1 == test_data.errors.argmin(axis=1)))
    assert accuracy >= 0.95
    assert ranker.plan(_context(1.5)).route[0] == "sift"
    assert ranker.plan(_context(-1.5)).route[0] == "xfeat"


def test_rule_feature_dominates_importance(ranker: LearnedRanker) -> None:
    shares = importance_by_group(ranker)
    # orb_matches is a correspondence feature; its group must carry most of the gain.
    assert max(shares, key=lambda g: shares[g]) == "correspondence"
    assert math.isclose(sum(shares.values()), 1.0)


def test_design_matrix_is_pair_major_with_one_hot() -> None:
    profiles = np.array([[1.0, np.nan], [2.0, 3.0]])
    X = design_matrix(profiles, [2, 0], n_estimators=3)
    assert X.shape == (4, 5)
    np.testing.assert_array_equal(X[:, :2], [[1.0, np.nan], [1.0, np.nan], [2.0, 3.0], [2.0, 3.0]])
    np.testing.assert_array_equal(X[:, 2:], [[0, 0, 1], [1, 0, 0], [0, 0, 1], [1, 0, 0]])


def test_training_rows_are_grouped_by_pair_with_aligned_labels(train_data: RankingData) -> None:
    names = feature_names("all")
    X, y, qid = training_matrices(train_data.take([0, 1, 2]), names)
    n = len(ESTIMATORS)
    assert X.shape == (3 * n, len(names) + n)
    assert qid.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]  # sorted, contiguous groups
    np.testing.assert_array_equal(X[:, len(names) :], np.tile(np.eye(n), (3, 1)))
    for p in range(3):
        errors = train_data.errors[p]
        assert y[p * n + int(errors.argmin())] == n - 1  # the best estimator: top relevance
        assert y[p * n + int(errors.argmax())] == 0


def test_unseen_estimator_is_ranked_last_unscored_and_said(ranker: LearnedRanker) -> None:
    route = ranker.plan(_context(1.0, ["orb_teblid", "sift", "xfeat", "akaze"]))
    assert route.route[-1] == "orb_teblid"
    assert "orb_teblid" not in route.scores
    assert "orb_teblid" in route.reason and "ranked last" in route.reason


def test_unseen_estimator_can_be_dropped_explicitly(train_data: RankingData) -> None:
    ranker = train_ranker(train_data.take(range(40)), FAST)
    dropping = LearnedRanker(ranker.booster, ranker.metadata, unseen="drop")
    route = dropping.plan(_context(1.0, ["orb_teblid", "sift"]))
    assert route.route == ["sift"]
    assert "orb_teblid" in route.dropped
    with pytest.raises(ValueError, match="none of the candidates"):
        dropping.plan(_context(1.0, ["orb_teblid"]))


def test_unavailable_estimators_are_just_not_candidates(ranker: LearnedRanker) -> None:
    route = ranker.plan(_context(-1.0, ["akaze", "xfeat"]))
    assert route.route == ["xfeat", "akaze"]
    assert set(route.scores) == {"akaze", "xfeat"}


def test_missing_features_are_nan_and_reported(ranker: LearnedRanker) -> None:
    route = ranker.plan(RouteContext(pair_id="p", features={}, candidates=ESTIMATORS))
    assert sorted(route.route) == sorted(ESTIMATORS)
    assert all(math.isfinite(s) for s in route.scores.values())
    assert (
        f"{len(feature_names('all'))} of {len(feature_names('all'))} features missing"
        in route.reason
    )


def test_features_of_another_schema_version_are_an_error(ranker: LearnedRanker) -> None:
    context = RouteContext(pair_id="p", features={"orb_match_count_v0": 3.0}, candidates=ESTIMATORS)
    with pytest.raises(FeatureSchemaError, match="another schema version"):
        ranker.plan(context)


def test_model_of_another_schema_version_is_refused(ranker: LearnedRanker, tmp_path: Path) -> None:
    ranker.save(tmp_path)
    meta = tmp_path / "ranker.meta.json"
    payload = json.loads(meta.read_text())
    payload["feature_schema_version"] = FEATURE_SCHEMA_VERSION + 1
    meta.write_text(json.dumps(payload))
    with pytest.raises(FeatureSchemaError, match="retrain"):
        LearnedRanker.from_pretrained(tmp_path)


def test_training_is_deterministic(train_data: RankingData) -> None:
    small = train_data.take(range(60))
    a, b = train_ranker(small, FAST), train_ranker(small, FAST)
    assert a.booster.save_raw("json") == b.booster.save_raw("json")


def test_save_and_load_round_trip(
    ranker: LearnedRanker, test_data: RankingData, tmp_path: Path
) -> None:
    model_path, _ = ranker.save(tmp_path)
    loaded = LearnedRanker.from_pretrained(tmp_path)
    profiles = test_data.columns(ranker.metadata.feature_names)[:10]
    np.testing.assert_allclose(
        loaded.score_profiles(profiles), ranker.score_profiles(profiles), rtol=1e-6
    )
    assert loaded.metadata.estimators == ESTIMATORS
    assert loaded.metadata.hyperparameters["n_estimators"] == 300
    model_path.write_bytes(model_path.read_bytes() + b" ")
    with pytest.raises(ValueError, match="checksum"):
        LearnedRanker.from_pretrained(tmp_path)
    with pytest.raises(FileNotFoundError, match="poseagent rank train"):
        LearnedRanker.from_pretrained(tmp_path / "nowhere")


def test_shipped_model_loads_and_ranks_the_bundled_sample() -> None:
    model_path, meta_path = resolve_model_paths(None)
    assert model_path.is_file() and meta_path.is_file(), "the shipped ranker is missing"
    ranker = LearnedRanker.from_pretrained()
    profile = json.loads(SAMPLE_PROFILE.read_text())
    assert profile["schema_version"] == ranker.metadata.feature_schema_version
    route = ranker.plan(
        RouteContext(
            pair_id=profile["pair_id"], features=profile["features"], candidates=ranker.estimators
        )
    )
    assert sorted(route.route) == sorted(ranker.estimators)
    assert set(route.scores) == set(ranker.estimators)
    assert all(math.isfinite(s) for s in route.scores.values())
    assert route.scores[route.route[0]] == max(route.scores.values())


def test_rank_decision_is_recorded_by_the_agent_planner(ranker: LearnedRanker) -> None:
    planner = PoseAgentPlanner(
        {"image0": "a.png", "image1": "b.png"}, ESTIMATORS, ranker, pair_id="p", profile_tool=None
    )
    reply = planner.next([Message.user("estimate")])
    (decision,) = reply.decisions
    assert (decision.source, decision.name) == ("planner", "rank")
    assert decision.payload["planner"] == "learned_ranker"
    assert set(decision.payload["scores"]) == set(ESTIMATORS)
    assert sorted(decision.payload["route"]) == sorted(ESTIMATORS)
    assert reply.tool_calls[0].name == f"estimate_{decision.payload['route'][0]}"
