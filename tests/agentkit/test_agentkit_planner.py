"""Planner replies: calls XOR final, deterministic ids, scripted planners that read the messages."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from agentkit.errors import PlannerOutputError
from agentkit.messages import Message, ToolResultBlock, ToolUseBlock
from agentkit.planner import (
    Decision,
    Planner,
    PlannerReply,
    ScriptedPlanner,
    make_tool_calls,
    next_step,
)


def test_reply_needs_calls_xor_final() -> None:
    call = ToolUseBlock(id="call_1_0", name="add", input={})
    with pytest.raises(PlannerOutputError, match="both"):
        PlannerReply(tool_calls=[call], final={"x": 1})
    with pytest.raises(PlannerOutputError, match="neither"):
        PlannerReply()
    with pytest.raises(PlannerOutputError, match="reuses"):
        PlannerReply(tool_calls=[call, call])
    # The same check applies to replies parsed from JSON (e.g. a model's output).
    with pytest.raises(PlannerOutputError):
        PlannerReply.model_validate_json('{"text": "thinking..."}')


def test_tool_call_ids_are_deterministic() -> None:
    calls = make_tool_calls(3, [("add", {"a": 1}), ("echo", {"text": "x"})])
    assert [c.id for c in calls] == ["call_3_0", "call_3_1"]
    assert calls == make_tool_calls(3, [("add", {"a": 1}), ("echo", {"text": "x"})])


def test_scripted_planner_from_steps_reads_the_conversation() -> None:
    def second(messages: Sequence[Message]) -> PlannerReply:
        (result,) = messages[-1].tool_results()
        return PlannerReply(final={"seen": result.output})

    first = PlannerReply(
        tool_calls=make_tool_calls(1, [("add", {"a": 1, "b": 2})]),
        decisions=[Decision(source="planner", name="route", payload={"order": ["add"]})],
    )
    planner = ScriptedPlanner([first, second], name="two_steps")
    assert isinstance(planner, Planner)
    assert planner.config() == {"script": "2 steps"}
    history = [Message.user("go")]
    assert planner.next(history) is first
    history += [
        Message.assistant(*first.tool_calls),
        Message(role="user", content=[ToolResultBlock(tool_use_id="call_1_0", output={"s": 3})]),
    ]
    assert next_step(history) == 2
    assert planner.next(history).final == {"seen": {"s": 3}}
    history.append(Message.assistant("done"))
    with pytest.raises(PlannerOutputError, match="has 2 steps, asked for step 3"):
        planner.next(history)


def test_scripted_planner_from_function() -> None:
    planner = ScriptedPlanner(lambda messages: PlannerReply(final={"n": len(messages)}))
    assert planner.next([Message.user("a"), Message.user("b")]).final == {"n": 2}
    assert planner.config() == {"script": "function"}
