"""Replay: re-run the loop on a recorded trace's tool outputs, with the same or another planner.

:class:`ReplayExecutor` answers each call from the recorded ``tool_call``/``tool_result`` pairs,
matched by tool name and canonical JSON of the input (a call made twice gets the recorded answers
in recorded order), and reports the recorded duration so latency budgets replay too.
:func:`replay` runs a planner against it and reports, per step, where the planner's decisions,
tool calls or final answer diverge from the recording. This is how a policy sweep runs without
executing a single tool.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from agentkit.errors import ReplayMismatchError, TraceFormatError
from agentkit.executor import ObservingExecutor, ToolExecutor, ToolOutcome
from agentkit.logging import get_logger
from agentkit.loop import AgentLoop, LoopLimits, RunResult
from agentkit.messages import Message, ToolUseBlock
from agentkit.planner import Planner
from agentkit.tool import ToolContext
from agentkit.trace import (
    DecisionEvent,
    MessageEvent,
    RunEnd,
    RunStart,
    ToolCallEvent,
    ToolResultEvent,
    TraceEvent,
    canonical_json,
    read_trace,
)

_log = get_logger(__name__)

CallKey = tuple[str, str]


def call_key(name: str, input: dict[str, Any]) -> CallKey:
    """How a call is matched against the recording: tool name + canonical JSON of its input."""
    return name, canonical_json(input)


class ReplayExecutor:
    """Answers tool calls from recorded events instead of running tools.

    ``strict``: a call the recording does not hold (or holds fewer times) raises
    :class:`ReplayMismatchError`, which the loop records as the call's error result before ending
    the run with status ``"error"``. Not strict: such a call goes to ``fallback`` when given (e.g.
    a live executor, or one reading a candidate table), otherwise it gets a ``replay_mismatch``
    error result and the run goes on. Every such call is kept in :attr:`unrecorded_calls`.
    """

    def __init__(
        self,
        events: Sequence[TraceEvent],
        strict: bool = True,
        fallback: ToolExecutor | None = None,
    ) -> None:
        if strict and fallback is not None:
            raise ValueError("a fallback executor is only used when strict=False")
        self.strict = strict
        self.fallback = fallback
        self.unrecorded_calls: list[dict[str, Any]] = []
        self._tool_names = _run_start(events).tools
        self._answers = _recorded_answers(events)

    @property
    def tool_names(self) -> list[str]:
        return list(self._tool_names)

    def execute(self, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
        answers = self._answers.get(call_key(call.name, call.input))
        if answers:
            recorded = answers.popleft()
            outcome = ToolOutcome(recorded.output, recorded.error, recorded.duration_s)
            if isinstance(self.fallback, ObservingExecutor):
                # Its tools may keep per-run state (e.g. what was verified so far): keep them
                # in step with the recording before they answer an unrecorded call.
                self.fallback.observe(call, outcome, ctx)
            return outcome
        reason = "used up" if answers is not None else "not recorded"
        message = f"call of tool '{call.name}' with this input is {reason} in the trace"
        self.unrecorded_calls.append(
            {"call_id": call.id, "name": call.name, "input": call.input, "reason": reason}
        )
        _log.info("replay divergence", call_id=call.id, tool=call.name, reason=reason)
        error = ReplayMismatchError(message, tool=call.name, input=call.input, reason=reason)
        if self.strict:
            raise error
        if self.fallback is not None:
            return self.fallback.execute(call, ctx)
        return ToolOutcome(None, error.to_record(), 0.0)


def _run_start(events: Sequence[TraceEvent]) -> RunStart:
    if not events or not isinstance(events[0], RunStart):
        raise TraceFormatError("a trace must begin with a run_start event")
    return events[0]


def _recorded_answers(events: Sequence[TraceEvent]) -> dict[CallKey, deque[ToolResultEvent]]:
    calls = {e.call_id: e for e in events if isinstance(e, ToolCallEvent)}
    answers: dict[CallKey, deque[ToolResultEvent]] = {}
    for event in events:
        if isinstance(event, ToolResultEvent) and event.call_id in calls:
            call = calls[event.call_id]
            answers.setdefault(call_key(call.name, call.input), deque()).append(event)
    return answers


class Divergence(BaseModel):
    """Where a replayed run differs from the recording.

    ``step``: the planner turn (1-based); for ``what="final"`` the last step of either run.
    ``expected``/``actual``: the recorded and replayed values (``None`` when one run has no such
    step): for ``decisions`` a list of ``{source, name, payload, reason}``, for ``tool_calls`` a
    list of ``{name, input}``, for ``final`` ``{status, final}``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    step: int
    what: Literal["decisions", "tool_calls", "final"]
    expected: Any
    actual: Any


@dataclass(frozen=True)
class ReplayReport:
    """The replayed run, where it diverged, and the calls the recording could not answer.

    ``identical``: no divergence and every call was answered from the recording.
    """

    result: RunResult
    divergences: list[Divergence]
    unrecorded_calls: list[dict[str, Any]] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return not self.divergences and not self.unrecorded_calls


def initial_messages(events: Sequence[TraceEvent]) -> list[Message]:
    """The messages a recorded run started from (base64 images come back elided)."""
    return [
        Message(role=e.role, content=e.content)
        for e in events
        if isinstance(e, MessageEvent) and e.step == 0
    ]


def replay(
    trace: str | Path | Sequence[TraceEvent],
    planner: Planner,
    strict: bool = True,
    *,
    fallback: ToolExecutor | None = None,
    limits: LoopLimits | None = None,
    trace_out: str | Path | None = None,
) -> ReplayReport:
    """Re-run a recorded run with ``planner`` on recorded tool outputs and compare.

    Uses the recorded seed, initial messages, config and limits (``limits`` overrides the latter).
    ``trace_out``: where to write the replay's own trace (``None``: in memory only). A trace cut
    short replays as far as it was recorded.
    """
    events = read_trace(trace).events if isinstance(trace, str | Path) else list(trace)
    start = _run_start(events)
    executor = ReplayExecutor(events, strict=strict, fallback=fallback)
    loop = AgentLoop(
        planner,
        executor,
        limits=limits or LoopLimits(**start.limits),
        versions=[name for name in start.versions if name != "python"],
        config=start.config,
    )
    result = loop.run(
        initial_messages(events),
        seed=start.seed,
        run_id=f"{start.run_id}-replay",
        trace_path=trace_out,
        replay_of=start.run_id,
    )
    return ReplayReport(
        result=result,
        divergences=compare_runs(events, result.events),
        unrecorded_calls=list(executor.unrecorded_calls),
    )


def compare_runs(expected: Sequence[TraceEvent], actual: Sequence[TraceEvent]) -> list[Divergence]:
    """Per step, the decisions and tool calls that differ, then the final answer if it differs."""
    recorded, replayed = _by_step(expected), _by_step(actual)
    divergences: list[Divergence] = []
    for step in sorted(set(recorded) | set(replayed)):
        old, new = recorded.get(step), replayed.get(step)
        for what in ("decisions", "tool_calls"):
            before = None if old is None else old[what]
            after = None if new is None else new[what]
            if before != after:
                divergences.append(Divergence(step=step, what=what, expected=before, actual=after))
    old_end, new_end = _ending(expected), _ending(actual)
    if old_end != new_end:
        last = max([*recorded, *replayed], default=0)
        divergences.append(Divergence(step=last, what="final", expected=old_end, actual=new_end))
    return divergences


def _by_step(events: Sequence[TraceEvent]) -> dict[int, dict[str, list[dict[str, Any]]]]:
    # Compared as JSON (model_dump mode="json"): a replayed run's in-memory payload holding a tuple
    # equals the recorded run's list once both are JSON, as they are in the files.
    steps: dict[int, dict[str, list[dict[str, Any]]]] = {}
    for event in events:
        if isinstance(event, DecisionEvent):
            entry = steps.setdefault(event.step, {"decisions": [], "tool_calls": []})
            entry["decisions"].append(
                event.model_dump(mode="json", include={"source", "name", "payload", "reason"})
            )
        elif isinstance(event, ToolCallEvent):
            entry = steps.setdefault(event.step, {"decisions": [], "tool_calls": []})
            entry["tool_calls"].append(event.model_dump(mode="json", include={"name", "input"}))
        elif isinstance(event, MessageEvent) and event.role == "assistant":
            # A turn that only answered still counts as a step of that run.
            steps.setdefault(event.step, {"decisions": [], "tool_calls": []})
    return steps


def _ending(events: Sequence[TraceEvent]) -> dict[str, Any] | None:
    for event in reversed(events):
        if isinstance(event, RunEnd):
            return event.model_dump(mode="json", include={"status", "final"})
    return None
