"""End-to-end: the PoseAgent planner over real estimator tools on the bundled sample."""

from pathlib import Path

import pytest

from agentkit.replay import replay
from agentkit.trace import read_trace
from agents.pose_agent import PoseAgent
from policies.fallback import FallbackConfig
from policies.fixed_order import FixedOrderPlanner
from tools.core.dataset import load_dataset
from tools.core.pair import ImagePair

ESTIMATORS = ["sift", "orb_teblid"]


@pytest.fixture(scope="module")
def agent() -> PoseAgent:
    return PoseAgent(FixedOrderPlanner(ESTIMATORS), ESTIMATORS)


@pytest.fixture(scope="module")
def easy_pair(sample_dir: Path) -> ImagePair:
    return load_dataset(sample_dir).pairs[0]


def test_agent_solves_an_easy_sample_pair(
    agent: PoseAgent, easy_pair: ImagePair, tmp_path: Path
) -> None:
    trace = tmp_path / "run.jsonl"
    result = agent.run(easy_pair, trace_path=trace)
    assert result.status == "ok"
    assert result.estimator == "sift"
    assert result.route == ESTIMATORS
    assert result.e_R is not None and result.e_R < 2.0
    assert "estimate_sift" in result.latency_s
    read = read_trace(trace)
    assert read.complete
    kinds = [event.kind for event in read.events]
    assert kinds[0] == "run_start" and kinds[-1] == "run_end"
    decisions = [e for e in read.events if e.kind == "decision"]
    assert [(d.source, d.name) for d in decisions] == [("planner", "rank"), ("policy", "accept")]


def test_exact_replay_reproduces_every_decision(
    agent: PoseAgent, easy_pair: ImagePair, tmp_path: Path
) -> None:
    trace = tmp_path / "run.jsonl"
    agent.run(easy_pair, trace_path=trace)
    report = replay(trace, agent.planner_for(easy_pair), strict=True)
    assert report.identical, report.divergences
    assert report.result.final is not None


def test_missing_image_gives_a_failure_with_reason_not_an_exception(
    agent: PoseAgent, easy_pair: ImagePair, tmp_path: Path
) -> None:
    broken = easy_pair.model_copy(update={"image1": tmp_path / "missing.png"})
    result = agent.run(broken, trace_path=tmp_path / "broken.jsonl")
    assert result.status == "failed"
    assert [e.status for e in result.executed] == ["failed", "failed"]
    assert "not found" in result.executed[0].message
    # Both estimators hit the same cause: the reason names it once, with both of them.
    names = ", ".join(e.estimator for e in result.executed)
    assert result.reason == f"no estimator returned a pose ({names}: {result.executed[0].message})"
    assert read_trace(tmp_path / "broken.jsonl").complete


def test_corrupt_image_fails_cleanly(
    agent: PoseAgent, easy_pair: ImagePair, tmp_path: Path
) -> None:
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    result = agent.run(easy_pair.model_copy(update={"image0": corrupt}))
    assert result.status == "failed"
    assert "cannot decode" in result.executed[0].message


def test_budget_limits_estimators_run(easy_pair: ImagePair, tmp_path: Path) -> None:
    agent = PoseAgent(FixedOrderPlanner(ESTIMATORS), ESTIMATORS, policy=FallbackConfig(K=1))
    broken = easy_pair.model_copy(update={"image1": tmp_path / "missing.png"})
    result = agent.run(broken)
    assert len(result.executed) == 1
    assert result.decision == "fallback"


def test_unknown_estimator_is_rejected_with_the_known_list() -> None:
    with pytest.raises(ValueError, match=r"unknown estimator 'sift2' \(known: .*sift"):
        PoseAgent(FixedOrderPlanner(["sift2"]), ["sift2"])


def test_wrong_but_valid_intrinsics_still_give_a_result_and_a_trace(
    agent: PoseAgent, easy_pair: ImagePair, tmp_path: Path
) -> None:
    # A focal length ten times too long: the estimators still run; the answer may be poor,
    # but the run ends with a result and a complete trace, never an exception.
    K = [[5354.0, 0.0, 320.1], [0.0, 5392.0, 247.6], [0.0, 0.0, 1.0]]
    wrong = easy_pair.model_copy(update={"K0": K, "K1": K})
    trace = tmp_path / "wrong_k.jsonl"
    result = agent.run(wrong, trace_path=trace)
    assert result.status in ("ok", "failed")
    assert result.executed and result.reason
    assert read_trace(trace).complete
