"""Replay: exact replay reproduces every decision; counterfactuals and sweeps over the tables."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from agentkit.messages import ToolUseBlock
from agentkit.tool import ToolContext
from agentkit.trace import ToolCallEvent, ToolResultEvent
from policies.fallback import FallbackConfig
from policies.fixed_order import FixedOrderPlanner
from poseagent.cli import main
from poseagent.traces import (
    GroundTruth,
    TableExecutor,
    load_summary,
    replay_trace,
    simulate_trace,
    sweep_policy,
)
from poseagent.traces.replay import policy_with
from tools.verifiers.registry import create_verifier

EXAMPLES = Path(__file__).resolve().parents[2] / "traces" / "examples"


def _table_rows(path: Path) -> dict[tuple[str, str], dict]:
    return {(r["pair_id"], r["estimator"]): r for r in pq.read_table(path).to_pylist()}


def test_exact_replay_reproduces_every_decision(trace_dir: Path) -> None:
    for path in [*sorted(trace_dir.glob("*.jsonl")), *sorted(EXAMPLES.glob("*.jsonl"))]:
        result = replay_trace(path)
        assert result.mode == "exact"
        assert result.identical, (path, result.divergences)
        assert result.replayed.decisions == result.recorded.decisions
    assert main(["trace", "replay", str(trace_dir)]) == 0


def test_recorded_traces_cover_accept_continue_and_fallback(trace_dir: Path) -> None:
    names = {d.name for p in trace_dir.glob("*.jsonl") for d in load_summary(p).policy}
    assert names >= {"accept", "continue", "fallback"}


def test_lightweight_replay_agrees_with_the_planner(trace_dir: Path) -> None:
    for path in sorted(trace_dir.glob("*.jsonl")):
        summary = load_summary(path)
        simulated = simulate_trace(summary)
        assert simulated.decisions == [p.name for p in summary.policy]
        assert simulated.estimator == summary.final["estimator"]  # type: ignore[index]
        # A stricter K=1 on the recorded outputs: the loop replay and the fast path agree.
        policy = policy_with(summary, K=1)
        assert replay_trace(path, policy=policy).replayed.decisions == (
            simulate_trace(summary, policy).decisions
        )


def test_counterfactual_k1_equals_rank1_from_the_tables(
    trace_dir: Path, candidate_table: Path, sample_dir: Path
) -> None:
    rows = _table_rows(candidate_table)
    # Reversed route: orb_teblid first, which the recorded runs on pair 0 never executed.
    planner = FixedOrderPlanner(["orb_teblid", "sift"])
    tables = TableExecutor(candidate_table, verifier=create_verifier("geometric"))
    truth = GroundTruth([sample_dir])
    for path in sorted(trace_dir.glob("*.jsonl")):
        summary = load_summary(path)
        result = replay_trace(
            path,
            route_planner=planner,
            policy=policy_with(summary, K=1),
            tables=tables,
            truth=truth,
        )
        assert result.mode == "counterfactual"
        assert result.replayed.executed == ["orb_teblid"]
        assert result.replayed.estimator == "orb_teblid"
        rank1 = rows[(summary.pair_id, "orb_teblid")]
        final = result.report.result.final
        assert final is not None
        np.testing.assert_allclose(np.ravel(final["cam1_from_cam0"]["R"]), rank1["R"])
        assert result.replayed.e_max == pytest.approx(rank1["e_max"], abs=1e-9)
    # The same over the tables alone (no trace, no verifier): K=1 is Rank-1 on every pair.
    [sweep] = sweep_policy(TableExecutor(candidate_table), planner, [FallbackConfig(K=1)])
    for pair in sweep.pairs:
        assert pair["executed"] == ["orb_teblid"]
        assert pair["e_max"] == pytest.approx(rows[(pair["pair_id"], "orb_teblid")]["e_max"])


def test_counterfactual_reports_where_decisions_change(
    trace_dir: Path, candidate_table: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = trace_dir / "pair0.jsonl"  # accepted at rank-1 with the default thresholds
    code = main(
        [
            *("trace", "replay", str(path), "--tau-r", "0.01", "--tau-t", "0.1", "--json"),
            *("--candidates", str(candidate_table), "--verifier", "geometric"),
        ]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)["replays"][0]
    assert not report["identical"]
    assert report["recorded"]["decisions"] == ["accept"]
    assert report["replayed"]["decisions"][0] == "continue"
    assert report["first_divergence_step"] is not None
    assert report["unrecorded_calls"][0]["name"] == "estimate_orb_teblid"
    assert report["recorded"]["e_max"] is not None  # truth found beside the sample's images


def test_counterfactual_live_verifier_sees_the_recorded_candidates(
    trace_dir: Path, candidate_table: Path
) -> None:
    """Past the recording, the live geometric verifier compares the new candidate with the
    recorded one, as the agent would have: its answer equals verifying both in a fresh run."""
    path = trace_dir / "pair0.jsonl"  # sift verified (recorded) and accepted at rank-1
    summary = load_summary(path)
    tables = TableExecutor(candidate_table, verifier=create_verifier("geometric"))
    policy = policy_with(summary, K=2, tau_R=0.01, tau_t=0.01)
    result = replay_trace(path, policy=policy, tables=tables)
    assert result.replayed.executed == ["sift", "orb_teblid"]
    events = result.report.result.events
    calls = [e for e in events if isinstance(e, ToolCallEvent) and e.name.startswith("verify_")]
    answers = {e.call_id: e.output for e in events if isinstance(e, ToolResultEvent)}
    assert len(calls) == 2  # the first answered from the recording, the second live
    replayed = answers[calls[1].call_id]
    assert replayed is not None

    def verify(inputs: list[dict]) -> dict:
        verifier, ctx = create_verifier("geometric"), ToolContext()
        outputs = [verifier.run(verifier.parse_input(i), ctx).model_dump() for i in inputs]
        return outputs[-1]

    with_peer = verify([calls[0].input, calls[1].input])
    alone = verify([calls[1].input])
    assert replayed["e_R_hat"] == pytest.approx(with_peer["e_R_hat"])
    assert replayed["e_t_hat"] == pytest.approx(with_peer["e_t_hat"])
    # The peer matters here, so the check above can tell the two apart.
    assert (alone["e_R_hat"], alone["e_t_hat"]) != pytest.approx(
        (with_peer["e_R_hat"], with_peer["e_t_hat"])
    )


def test_policy_sweep_over_tables_with_predictions(candidate_table: Path) -> None:
    rows = _table_rows(candidate_table)
    # Predictions = the true errors: a perfect verifier accepts what truly passes the thresholds.
    predictions = {key: (r["e_R"], r["e_t"]) for key, r in rows.items() if r["status"] == "ok"}
    tables = TableExecutor(candidate_table, verifier_predictions=predictions)
    configs = [FallbackConfig(K=k) for k in (1, 2)] + [FallbackConfig(K=4, tau_R=0.01, tau_t=0.01)]
    results = sweep_policy(tables, FixedOrderPlanner(["sift", "orb_teblid"]), configs)
    assert [r.config.K for r in results] == [1, 2, 4]
    assert results[0].summary["mean_executed"] == 1.0
    assert results[2].summary["mean_executed"] == 2.0  # nothing passes: every estimator runs
    for result in results:
        assert 0.0 <= result.summary["auc@10"] <= 1.0


def test_table_executor_answers_and_misses(candidate_table: Path) -> None:
    rows = _table_rows(candidate_table)
    pair_id = next(iter(rows))[0]
    executor = TableExecutor(candidate_table).for_pair(pair_id)
    ctx = ToolContext(seed=0)
    outcome = executor.execute(ToolUseBlock(id="c0", name="estimate_sift", input={}), ctx)
    assert outcome.output is not None
    assert outcome.output["candidate"]["status"] == rows[(pair_id, "sift")]["status"]
    missing = executor.execute(ToolUseBlock(id="c1", name="estimate_xfeat", input={}), ctx)
    assert missing.error is not None and missing.error["kind"] == "table_miss"
    verify = executor.execute(
        ToolUseBlock(id="c2", name="verify_geometric", input={"candidate": {"status": "failed"}}),
        ctx,
    )
    assert verify.output is not None and verify.output["status"] == "no_pose"
