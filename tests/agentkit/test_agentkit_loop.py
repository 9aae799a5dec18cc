"""The loop over real toy tools: results, recorded errors, time limits, step limits, determinism."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from agentkit_toys import FakeClock, SumUntilPlanner, toy_registry, user

from agentkit.errors import PlannerOutputError
from agentkit.executor import LiveExecutor
from agentkit.loop import AgentLoop, LoopLimits, RunResult
from agentkit.messages import Message
from agentkit.planner import Decision, PlannerReply, ScriptedPlanner, make_tool_calls, next_step
from agentkit.trace import (
    DecisionEvent,
    ErrorEvent,
    RunEnd,
    RunStart,
    ToolResultEvent,
    canonical_events,
    read_trace,
)


def run_calls(
    calls: Sequence[tuple[str, dict[str, Any]]],
    executor: LiveExecutor | None = None,
    **loop_args: Any,
) -> RunResult:
    """One step running ``calls``, then a final answer listing what the planner read back."""

    def answer(messages: Sequence[Message]) -> PlannerReply:
        results = messages[-1].tool_results()
        return PlannerReply(final={"results": [[r.is_error, r.output, r.content] for r in results]})

    planner = ScriptedPlanner([PlannerReply(tool_calls=make_tool_calls(1, calls)), answer])
    loop = AgentLoop(planner, executor or LiveExecutor(toy_registry()), **loop_args)
    return loop.run(user("go"), seed=7)


def results_of(result: RunResult) -> list[ToolResultEvent]:
    return [e for e in result.events if isinstance(e, ToolResultEvent)]


def test_scripted_planner_drives_real_tools(tmp_path: Path) -> None:
    result = AgentLoop(
        SumUntilPlanner(target=3),
        LiveExecutor(toy_registry()),
        trace_path=tmp_path / "run.jsonl",
        config={"experiment": "toy"},
    ).run(user("count to 3"), seed=1)
    assert (result.status, result.final, result.steps) == ("final", {"total": 3}, 4)
    assert [r.output for r in results_of(result)] == [{"sum": 1}, {"sum": 2}, {"sum": 3}]
    start = result.events[0]
    assert isinstance(start, RunStart)
    assert start.planner == "sum_until" and start.planner_config == {"target": 3, "increment": 1}
    assert start.config == {"experiment": "toy"} and start.seed == 1
    assert "python" in start.versions and "add" in start.tools
    decisions = [e for e in result.events if isinstance(e, DecisionEvent)]
    assert [d.name for d in decisions] == ["continue"] * 3 + ["accept"]
    assert decisions[-1].payload == {"total": 3, "target": 3}
    assert set(result.latency) == {"planner", "add", "total"}
    assert [m.role for m in result.messages] == ["user"] + ["assistant", "user"] * 3 + ["assistant"]
    assert result.trace_path == tmp_path / "run.jsonl"


def test_same_inputs_and_seed_give_the_same_trace(tmp_path: Path) -> None:
    def once(name: str) -> RunResult:
        loop = AgentLoop(SumUntilPlanner(target=2), LiveExecutor(toy_registry()))
        return loop.run(user("again"), seed=5, trace_path=tmp_path / name)

    first, second = once("a.jsonl"), once("b.jsonl")
    assert first.run_id == second.run_id
    assert canonical_events(first.events) == canonical_events(second.events)
    on_disk = read_trace(tmp_path / "a.jsonl").events
    assert canonical_events(on_disk) == canonical_events(first.events)
    other_seed = AgentLoop(SumUntilPlanner(target=2), LiveExecutor(toy_registry())).run(
        user("again"), seed=6
    )
    assert other_seed.run_id != first.run_id


def test_fake_clock_makes_timings_deterministic() -> None:
    def timed() -> RunResult:
        clock = FakeClock()
        executor = LiveExecutor(toy_registry(), clock=clock)
        return AgentLoop(SumUntilPlanner(target=2), executor, clock=clock).run(user("t"))

    first, second = timed(), timed()
    assert [e.model_dump() for e in first.events] == [e.model_dump() for e in second.events]
    assert first.latency["total"] > first.latency["add"] > 0


@pytest.mark.parametrize(
    ("bad_input", "field"),
    [({"a": "one", "b": 2}, "a"), ({"a": 1}, "(root)"), ({"a": 1, "b": 2.5}, "b")],
)
def test_bad_tool_input_is_a_recorded_error_and_the_loop_goes_on(
    bad_input: dict[str, Any], field: str
) -> None:
    result = run_calls([("add", bad_input), ("add", {"a": 1, "b": 2})])
    bad, good = results_of(result)
    assert bad.is_error and bad.error is not None and bad.error["kind"] == "tool_input"
    assert f"field '{field}'" in bad.error["message"]
    assert good.output == {"sum": 3}
    assert result.status == "final"
    # The planner read the error as a tool result and carried on.
    (seen_bad, seen_good) = result.final["results"]  # type: ignore[index]
    assert seen_bad[0] is True and "tool_input" in seen_bad[2]
    assert seen_good == [False, {"sum": 3}, ""]


def test_raising_tool_is_a_recorded_error_without_traceback() -> None:
    result = run_calls([("boom", {"text": "x"}), ("echo", {"text": "still here"})])
    boom, echo = results_of(result)
    assert boom.error is not None and boom.error["kind"] == "tool_execution"
    assert boom.error["message"] == "tool 'boom' raised ZeroDivisionError: boom: x"
    assert "Traceback" not in boom.model_dump_json()
    assert echo.output == {"text": "still here", "call_id": "call_1_1"}
    assert result.status == "final"


def test_unknown_tool_and_wrong_output_are_recorded_errors() -> None:
    result = run_calls([("nope", {}), ("wrong_output", {"text": "x"})])
    unknown, wrong = results_of(result)
    assert unknown.error is not None and unknown.error["kind"] == "unknown_tool"
    assert "known: add, boom, echo" in unknown.error["message"]
    assert wrong.error is not None and wrong.error["kind"] == "tool_output"
    assert result.status == "final"


def test_tool_overrunning_its_limit_times_out_and_the_loop_goes_on() -> None:
    executor = LiveExecutor(toy_registry(), time_limit_s=5.0, per_tool_limits={"sleep": 0.05})
    started = time.perf_counter()
    result = run_calls(
        [("sleep", {"seconds": 0.5}), ("sleep", {"seconds": 0.5}), ("add", {"a": 2, "b": 2})],
        executor=executor,
    )
    assert time.perf_counter() - started < 0.45  # the loop did not wait for the stray threads
    first, second, add = results_of(result)
    for timed_out in (first, second):
        assert timed_out.error is not None and timed_out.error["kind"] == "tool_timeout"
        assert "0.05 s" in timed_out.error["message"]
    assert add.output == {"sum": 4}  # ran in a worker despite two busy stray threads
    assert result.status == "final"


def test_limited_tools_reuse_worker_threads() -> None:
    executor = LiveExecutor(toy_registry(), time_limit_s=1.0)
    run_calls([("add", {"a": i, "b": 1}) for i in range(20)], executor=executor)
    assert executor._workers.threads_started == 1


def test_per_tool_limits_must_name_known_tools() -> None:
    with pytest.raises(ValueError, match=r"unknown tools \['sleeep'\] \(known: add"):
        LiveExecutor(toy_registry(), per_tool_limits={"sleeep": 1.0})
    with pytest.raises(ValueError, match="> 0"):
        LiveExecutor(toy_registry(), time_limit_s=0)


def test_max_steps_is_enforced() -> None:
    result = AgentLoop(
        SumUntilPlanner(target=100), LiveExecutor(toy_registry()), LoopLimits(max_steps=3)
    ).run(user("too far"))
    assert (result.status, result.final, result.steps) == ("limit", None, 3)
    assert len(results_of(result)) == 3
    (error,) = [e for e in result.events if isinstance(e, ErrorEvent)]
    assert (
        error.error["kind"] == "limit_exceeded" and error.error["details"]["limit"] == "max_steps"
    )
    end = result.events[-1]
    assert isinstance(end, RunEnd) and end.status == "limit"


def test_tool_time_budget_answers_unrun_calls() -> None:
    clock = FakeClock(tick=1.0)  # every clock read is one second later
    executor = LiveExecutor(toy_registry(), clock=clock)
    result = run_calls(
        [("add", {"a": 1, "b": 1}), ("add", {"a": 2, "b": 2})],
        executor=executor,
        limits=LoopLimits(tool_time_s=0.5),
        clock=clock,
    )
    ran, skipped = results_of(result)
    assert ran.output == {"sum": 2}
    assert skipped.error is not None and skipped.error["kind"] == "limit_exceeded"
    assert "not run" in skipped.error["message"]
    assert result.status == "limit" and result.steps == 1


def test_total_time_limit_stops_before_the_next_turn() -> None:
    clock = FakeClock(tick=1.0)
    result = AgentLoop(
        SumUntilPlanner(target=100),
        LiveExecutor(toy_registry(), clock=clock),
        LoopLimits(total_time_s=10.0),
        clock=clock,
    ).run(user("slow"))
    assert result.status == "limit" and 1 <= result.steps < 10


def test_planner_output_error_ends_the_run_with_an_error_event(tmp_path: Path) -> None:
    def confused(messages: Sequence[Message]) -> PlannerReply:
        if next_step(messages) == 1:
            return PlannerReply(tool_calls=make_tool_calls(1, [("echo", {"text": "a"})]))
        return PlannerReply()  # neither calls nor final: PlannerOutputError

    loop = AgentLoop(ScriptedPlanner(confused), LiveExecutor(toy_registry()))
    result = loop.run(user("x"), trace_path=tmp_path / "t.jsonl")
    assert result.status == "error" and result.final is None
    (error,) = [e for e in result.events if isinstance(e, ErrorEvent)]
    assert error.error["kind"] == "planner_output" and error.step == 2
    assert read_trace(tmp_path / "t.jsonl").complete


def test_reused_tool_use_ids_are_a_planner_error() -> None:
    same = PlannerReply(tool_calls=make_tool_calls(1, [("echo", {"text": "a"})]))
    result = AgentLoop(ScriptedPlanner([same, same]), LiveExecutor(toy_registry())).run(user("x"))
    assert result.status == "error"
    errors = [e for e in result.events if isinstance(e, ErrorEvent)]
    assert "reused tool-use ids ['call_1_0']" in errors[0].error["message"]


def test_a_planner_bug_still_finishes_the_trace(tmp_path: Path) -> None:
    def buggy(messages: Sequence[Message]) -> PlannerReply:
        raise KeyError("oops")

    loop = AgentLoop(ScriptedPlanner(buggy), LiveExecutor(toy_registry()))
    with pytest.raises(KeyError):
        loop.run(user("x"), trace_path=tmp_path / "t.jsonl")
    read = read_trace(tmp_path / "t.jsonl")
    assert read.complete
    end = read.events[-1]
    assert isinstance(end, RunEnd) and end.status == "error"


def test_run_needs_messages_and_limits_are_checked() -> None:
    loop = AgentLoop(SumUntilPlanner(target=1), LiveExecutor(toy_registry()))
    with pytest.raises(ValueError, match="at least one"):
        loop.run([])
    with pytest.raises(ValueError, match="max_steps"):
        LoopLimits(max_steps=0)


def test_planner_output_error_is_importable_from_the_package() -> None:
    import agentkit

    assert agentkit.PlannerOutputError is PlannerOutputError


def test_non_json_payload_fails_loudly_but_the_trace_ends(tmp_path: Path) -> None:
    reply = PlannerReply(
        final={"ok": True},
        decisions=[Decision(source="policy", name="x", payload={"obj": object()})],
    )
    loop = AgentLoop(ScriptedPlanner([reply]), LiveExecutor(toy_registry()))
    with pytest.raises(ValueError, match="serialize"):
        loop.run(user("x"), trace_path=tmp_path / "t.jsonl")
    read = read_trace(tmp_path / "t.jsonl")
    assert read.complete and read.events[-2].error["kind"] == "internal"  # type: ignore[union-attr]
