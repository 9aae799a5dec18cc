"""Replay: recorded tool outputs reproduce a run; another planner's divergences are reported."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pytest
from agentkit_toys import SumUntilPlanner, toy_registry, user

from agentkit.errors import ReplayMismatchError
from agentkit.executor import LiveExecutor, ToolOutcome
from agentkit.loop import AgentLoop, RunResult
from agentkit.messages import Message, ToolUseBlock
from agentkit.planner import PlannerReply, ScriptedPlanner, make_tool_calls
from agentkit.replay import ReplayExecutor, replay
from agentkit.tool import ToolContext
from agentkit.trace import ToolResultEvent, canonical_events, read_trace


class CountingRegistryExecutor(LiveExecutor):
    """A live executor that counts how many calls really ran."""

    calls = 0

    def execute(self, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
        type(self).calls += 1
        return super().execute(call, ctx)


def record(path: Path, target: int = 3) -> RunResult:
    loop = AgentLoop(SumUntilPlanner(target=target), LiveExecutor(toy_registry()))
    return loop.run(user("count"), seed=11, trace_path=path)


def test_exact_replay_reproduces_the_run(tmp_path: Path) -> None:
    original = record(tmp_path / "run.jsonl")
    report = replay(
        tmp_path / "run.jsonl", SumUntilPlanner(target=3), trace_out=tmp_path / "r.jsonl"
    )
    assert report.identical and report.divergences == [] and report.unrecorded_calls == []
    assert canonical_events(report.result.events) == canonical_events(original.events)
    assert report.result.final == original.final == {"total": 3}
    replayed = read_trace(tmp_path / "r.jsonl")
    assert replayed.complete
    assert replayed.events[0].replay_of == original.run_id  # type: ignore[union-attr]
    # Recorded durations come back, so latency budgets replay as well.
    recorded = [e.duration_s for e in original.events if isinstance(e, ToolResultEvent)]
    again = [e.duration_s for e in report.result.events if isinstance(e, ToolResultEvent)]
    assert again == recorded


def test_counterfactual_planner_reports_divergences(tmp_path: Path) -> None:
    record(tmp_path / "run.jsonl", target=3)
    # A stricter policy: accept at 2. Steps 1-2 match, step 3 answers instead of calling add.
    report = replay(tmp_path / "run.jsonl", SumUntilPlanner(target=2), strict=True)
    assert not report.identical
    assert report.result.final == {"total": 2}
    by_step = {(d.step, d.what): d for d in report.divergences}
    assert min(step for step, _ in by_step) == 1  # the decision payload names the new target
    step3 = by_step[(3, "tool_calls")]
    assert step3.expected == [{"name": "add", "input": {"a": 2, "b": 1}}]
    assert step3.actual == []
    assert by_step[(3, "decisions")].actual[0]["name"] == "accept"
    final = next(d for d in report.divergences if d.what == "final")
    assert final.expected == {"status": "final", "final": {"total": 3}}
    assert final.actual == {"status": "final", "final": {"total": 2}}


def test_strict_replay_stops_at_an_unrecorded_call(tmp_path: Path) -> None:
    record(tmp_path / "run.jsonl", target=2)
    report = replay(tmp_path / "run.jsonl", SumUntilPlanner(target=4, increment=2), strict=True)
    assert report.result.status == "error"
    assert report.unrecorded_calls[0]["input"] == {"a": 0, "b": 2}
    results = [e for e in report.result.events if isinstance(e, ToolResultEvent)]
    assert results[0].error is not None and results[0].error["kind"] == "replay_mismatch"


def test_lenient_replay_falls_back_and_records_the_divergence(tmp_path: Path) -> None:
    record(tmp_path / "run.jsonl", target=2)
    fallback = CountingRegistryExecutor(toy_registry())
    report = replay(
        tmp_path / "run.jsonl", SumUntilPlanner(target=3), strict=False, fallback=fallback
    )
    assert report.result.final == {"total": 3}
    assert CountingRegistryExecutor.calls == 1  # only the call the trace did not hold ran
    assert [c["input"] for c in report.unrecorded_calls] == [{"a": 2, "b": 1}]
    assert not report.identical


class ObservingFallback(LiveExecutor):
    """A fallback that keeps, in order, what it saw answered and what it ran itself."""

    def __init__(self) -> None:
        super().__init__(toy_registry())
        self.seen: list[tuple[str, dict, dict | None]] = []

    def observe(self, call: ToolUseBlock, outcome: ToolOutcome, ctx: ToolContext) -> None:
        self.seen.append(("recorded", call.input, outcome.output))

    def execute(self, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
        outcome = super().execute(call, ctx)
        self.seen.append(("ran", call.input, outcome.output))
        return outcome


def test_an_observing_fallback_sees_the_recorded_calls_first(tmp_path: Path) -> None:
    record(tmp_path / "run.jsonl", target=2)
    fallback = ObservingFallback()
    replay(tmp_path / "run.jsonl", SumUntilPlanner(target=3), strict=False, fallback=fallback)
    assert fallback.seen == [
        ("recorded", {"a": 0, "b": 1}, {"sum": 1}),
        ("recorded", {"a": 1, "b": 1}, {"sum": 2}),
        ("ran", {"a": 2, "b": 1}, {"sum": 3}),
    ]


def test_lenient_replay_without_fallback_answers_with_an_error(tmp_path: Path) -> None:
    events = record(tmp_path / "run.jsonl", target=1).events
    executor = ReplayExecutor(events, strict=False)
    ctx = ToolContext()
    recorded = executor.execute(ToolUseBlock(id="x", name="add", input={"b": 1, "a": 0}), ctx)
    assert recorded.output == {"sum": 1}  # key order of the input does not matter
    used_up = executor.execute(ToolUseBlock(id="y", name="add", input={"a": 0, "b": 1}), ctx)
    assert used_up.error is not None and "used up" in used_up.error["message"]
    with pytest.raises(ValueError, match="strict=False"):
        ReplayExecutor(events, strict=True, fallback=LiveExecutor(toy_registry()))
    with pytest.raises(ReplayMismatchError, match="not recorded"):
        ReplayExecutor(events).execute(ToolUseBlock(id="z", name="echo", input={}), ctx)


def test_repeated_calls_replay_in_recorded_order(tmp_path: Path) -> None:
    def twice(messages: Sequence[Message]) -> PlannerReply:
        if len(messages) == 1:
            calls = [("echo", {"text": "same"}), ("echo", {"text": "same"})]
            return PlannerReply(tool_calls=make_tool_calls(1, calls))
        return PlannerReply(final={"ids": [r.output for r in messages[-1].tool_results()]})

    planner = ScriptedPlanner(twice)
    AgentLoop(planner, LiveExecutor(toy_registry())).run(user("x"), trace_path=tmp_path / "t.jsonl")
    report = replay(tmp_path / "t.jsonl", planner)
    assert report.identical
    assert report.result.final == {
        "ids": [{"text": "same", "call_id": "call_1_0"}, {"text": "same", "call_id": "call_1_1"}]
    }
