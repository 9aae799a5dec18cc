"""The message loop: planner → tool calls → results → planner, until a final answer or a limit.

Each planner turn is one *step* (numbered from 1). A step records the planner's decisions and its
assistant message, then runs each tool call (``tool_call`` and ``tool_result`` events) and appends
one user message holding every result, so every call is always answered. Nothing a planner or a
tool does wrong escapes as a traceback: a bad tool call is an error result the planner reads, a
planner reply that cannot be understood ends the run with status ``"error"``.

With the same planner, tools, initial messages and seed, two runs produce the same trace except
for timing and run-id fields: compare them with :func:`agentkit.trace.canonical_events`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel

from agentkit.errors import AgentKitError, LimitExceededError, PlannerOutputError
from agentkit.executor import ToolExecutor, ToolOutcome
from agentkit.logging import get_logger
from agentkit.messages import (
    Block,
    Message,
    TextBlock,
    ToolResultBlock,
    ToolUseBlock,
    elide_message,
)
from agentkit.planner import Planner, PlannerReply
from agentkit.tool import ToolContext
from agentkit.trace import (
    DecisionEvent,
    ErrorEvent,
    MessageEvent,
    RunEnd,
    RunStart,
    ToolCallEvent,
    ToolResultEvent,
    TraceEvent,
    TraceWriter,
    collect_versions,
)

_log = get_logger(__name__)

Clock = Callable[[], float]
RunStatus = Literal["final", "limit", "error"]


@dataclass(frozen=True)
class LoopLimits:
    """When the loop stops without a final answer (status ``"limit"``).

    ``max_steps``: planner turns, the final-answer turn included. ``total_time_s``: wall time of the
    run, checked before each planner turn and each tool call. ``tool_time_s``: the summed duration
    of all tool calls of the run (a compute budget), checked before each call. The per-call time
    limit is the executor's business (:class:`~agentkit.executor.LiveExecutor`). A call that is not
    run because a limit was hit still gets an error result, so every call is answered.
    """

    max_steps: int = 16
    total_time_s: float | None = None
    tool_time_s: float | None = None

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        for name in ("total_time_s", "tool_time_s"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ValueError(f"{name} must be > 0 s, got {value}")

    def to_record(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class RunResult:
    """The outcome of :meth:`AgentLoop.run`.

    ``final``: the planner's final answer (``None`` unless ``status == "final"``). ``messages``: the
    whole conversation (images not elided). ``steps``: planner turns taken. ``latency``: seconds
    per tool name (summed), plus ``"planner"`` and ``"total"``. ``events``: every trace event, also
    when no trace file was written.
    """

    run_id: str
    status: RunStatus
    final: dict[str, Any] | None
    messages: list[Message]
    steps: int
    trace_path: Path | None
    latency: dict[str, float]
    events: list[TraceEvent] = field(repr=False)


def derive_run_id(seed: int, planner_name: str, initial_messages: Sequence[Message]) -> str:
    """A run id that is a function of the inputs: the same run gets the same id.

    Hashes the messages with base64 images elided (as traces hold them), so a replay from a trace
    derives the id of the original run.
    """
    payload = json.dumps(
        {
            "seed": seed,
            "planner": planner_name,
            "messages": [elide_message(m).model_dump(mode="json") for m in initial_messages],
        },
        sort_keys=True,
        separators=(",", ":"),
    )
    return f"run_{hashlib.sha256(payload.encode()).hexdigest()[:16]}"


class _Recorder:
    """Numbers events, stamps them with the run clock, keeps them and writes them if asked."""

    def __init__(self, writer: TraceWriter | None, clock: Clock, start: float) -> None:
        self.events: list[TraceEvent] = []
        self._writer = writer
        self._clock = clock
        self._start = start

    def emit(self, event_type: type[BaseModel], **fields: Any) -> None:
        event: Any = event_type(seq=len(self.events), t=self._clock() - self._start, **fields)
        # Written before it is kept: an event that cannot be serialised (a payload that is not
        # JSON) raises here and is then in neither the file nor the in-memory list.
        if self._writer is not None:
            self._writer.write(event)
        self.events.append(event)

    def message(self, step: int, message: Message) -> None:
        elided = elide_message(message)
        self.emit(MessageEvent, step=step, role=elided.role, content=elided.content)


class AgentLoop:
    """Drives one planner over one executor, recording everything in a trace.

    ``trace_path``: where :meth:`run` writes its JSONL trace by default (``None``: events are kept
    in memory only). ``versions``: recorded in run_start; either a ready mapping or package names
    to look up (python is always added). ``config``: the caller's run configuration, recorded
    verbatim (must be JSON). ``clock``: the time source, injectable for deterministic tests.
    """

    def __init__(
        self,
        planner: Planner,
        executor: ToolExecutor,
        limits: LoopLimits | None = None,
        trace_path: str | Path | None = None,
        versions: Mapping[str, str] | Sequence[str] = ("pydantic",),
        config: Mapping[str, Any] | None = None,
        clock: Clock = time.perf_counter,
    ) -> None:
        self.planner = planner
        self.executor = executor
        self.limits = limits or LoopLimits()
        self.trace_path = Path(trace_path) if trace_path is not None else None
        if isinstance(versions, Mapping):
            self.versions = {**collect_versions(), **versions}
        else:
            self.versions = collect_versions(versions)
        self.config = dict(config or {})
        self.clock = clock

    def run(
        self,
        initial_messages: Sequence[Message],
        seed: int = 0,
        *,
        run_id: str | None = None,
        trace_path: str | Path | None = None,
        replay_of: str | None = None,
    ) -> RunResult:
        """Run until the planner answers, a limit is hit, or the planner fails.

        ``trace_path`` overrides the loop's default for this run (one file per run). ``run_id``
        overrides :func:`derive_run_id`. ``replay_of`` marks the trace as a replay of that run.
        """
        if not initial_messages:
            raise ValueError("a run needs at least one initial message")
        path = Path(trace_path) if trace_path is not None else self.trace_path
        run_id = run_id or derive_run_id(seed, self.planner.name, initial_messages)
        writer = TraceWriter(path) if path is not None else None
        try:
            return _Run(self, run_id, seed, path, writer, replay_of).execute(initial_messages)
        finally:
            if writer is not None:
                writer.close()


class _Run:
    """The state of one run; :meth:`execute` is the loop itself."""

    def __init__(
        self,
        loop: AgentLoop,
        run_id: str,
        seed: int,
        path: Path | None,
        writer: TraceWriter | None,
        replay_of: str | None,
    ) -> None:
        self.loop = loop
        self.limits = loop.limits
        self.clock = loop.clock
        self.run_id = run_id
        self.seed = seed
        self.path = path
        self.replay_of = replay_of
        self.start = self.clock()
        self.recorder = _Recorder(writer, self.clock, self.start)
        self.ctx = ToolContext(seed=seed)
        self.messages: list[Message] = []
        self.latency: dict[str, float] = {"planner": 0.0}
        self.tool_time = 0.0
        self.steps = 0
        self.seen_call_ids: set[str] = set()

    def execute(self, initial_messages: Sequence[Message]) -> RunResult:
        loop = self.loop
        self.recorder.emit(
            RunStart,
            run_id=self.run_id,
            seed=self.seed,
            planner=loop.planner.name,
            planner_config=loop.planner.config(),
            config=loop.config,
            limits=self.limits.to_record(),
            versions=loop.versions,
            tools=list(loop.executor.tool_names),
            replay_of=self.replay_of,
        )
        for message in initial_messages:
            self._append(0, message)
        _log.info("run start", run_id=self.run_id, planner=loop.planner.name, seed=self.seed)
        try:
            status, final = self._loop()
        except Exception as e:
            # A bug (not a recognised error kind) in the planner or executor: finish the trace so
            # it stays complete and auditable, then let the bug surface.
            self._error(
                {
                    "kind": "internal",
                    "message": f"{type(e).__name__}: {e}",
                    "details": {"exception": type(e).__name__},
                }
            )
            self._end("error", None)
            raise
        return self._end(status, final)

    def _loop(self) -> tuple[RunStatus, dict[str, Any] | None]:
        while True:
            limit = self._limit_hit(before="planner")
            if limit is not None:
                self._error(limit.to_record())
                return "limit", None
            self.steps += 1
            reply = self._ask_planner()
            if reply is None:
                return "error", None
            for decision in reply.decisions:
                self.recorder.emit(DecisionEvent, step=self.steps, **decision.model_dump())
            self._append(self.steps, _assistant_message(reply))
            if reply.final is not None:
                return "final", reply.final
            fatal = self._run_calls(reply.tool_calls)
            if fatal is not None:
                self._error(fatal.to_record())
                return ("limit" if isinstance(fatal, LimitExceededError) else "error"), None

    def _ask_planner(self) -> PlannerReply | None:
        started = self.clock()
        try:
            reply = self.loop.planner.next(self.messages)
            if not isinstance(reply, PlannerReply):
                raise PlannerOutputError(
                    f"planner '{self.loop.planner.name}' returned {type(reply).__name__}, "
                    "expected PlannerReply"
                )
            reused = sorted({c.id for c in reply.tool_calls} & self.seen_call_ids)
            if reused:
                raise PlannerOutputError(f"planner reused tool-use ids {reused}", ids=reused)
        except PlannerOutputError as e:
            self.latency["planner"] += self.clock() - started
            _log.warning("planner output error", run_id=self.run_id, error=e.message)
            self._error(e.to_record())
            return None
        self.latency["planner"] += self.clock() - started
        self.seen_call_ids.update(c.id for c in reply.tool_calls)
        return reply

    def _run_calls(self, calls: Sequence[ToolUseBlock]) -> AgentKitError | None:
        """Run one step's calls; returns the error that must end the run, if any."""
        results: list[Block] = []
        fatal: AgentKitError | None = None
        for call in calls:
            self.recorder.emit(
                ToolCallEvent, step=self.steps, call_id=call.id, name=call.name, input=call.input
            )
            if fatal is None:
                fatal = self._limit_hit(before="tool")
            if fatal is not None:
                # Not run, but answered: every tool_use needs its tool_result (the API insists).
                outcome = ToolOutcome(None, _not_run(fatal, call), 0.0)
            else:
                outcome, fatal = self._execute(call)
            self.latency[call.name] = self.latency.get(call.name, 0.0) + outcome.duration_s
            self.tool_time += outcome.duration_s
            self.recorder.emit(
                ToolResultEvent,
                step=self.steps,
                call_id=call.id,
                name=call.name,
                output=outcome.output,
                is_error=outcome.is_error,
                error=outcome.error,
                duration_s=outcome.duration_s,
            )
            results.append(_result_block(call, outcome))
        self._append(self.steps, Message(role="user", content=results))
        return fatal

    def _execute(self, call: ToolUseBlock) -> tuple[ToolOutcome, AgentKitError | None]:
        # A fresh context per call that shares the run's cache dict (dataclasses.replace is slower).
        ctx = ToolContext(seed=self.ctx.seed, cache=self.ctx.cache, call_id=call.id)
        started = self.clock()
        try:
            return self.loop.executor.execute(call, ctx), None
        except AgentKitError as e:
            # An executor (not a tool) refusing, e.g. strict replay meeting an unrecorded call:
            # the call is answered with the error and the run stops.
            return ToolOutcome(None, e.to_record(), self.clock() - started), e

    def _limit_hit(self, before: Literal["planner", "tool"]) -> LimitExceededError | None:
        limits = self.limits
        if before == "planner" and self.steps >= limits.max_steps:
            return LimitExceededError(
                f"no final answer after {limits.max_steps} steps (max_steps)",
                limit="max_steps",
                value=limits.max_steps,
            )
        elapsed = self.clock() - self.start
        if limits.total_time_s is not None and elapsed >= limits.total_time_s:
            return LimitExceededError(
                f"run time {elapsed:.3f} s reached total_time_s={limits.total_time_s:g}",
                limit="total_time_s",
                value=limits.total_time_s,
            )
        if limits.tool_time_s is not None and self.tool_time >= limits.tool_time_s:
            return LimitExceededError(
                f"tool time {self.tool_time:.3f} s reached tool_time_s={limits.tool_time_s:g}",
                limit="tool_time_s",
                value=limits.tool_time_s,
            )
        return None

    def _append(self, step: int, message: Message) -> None:
        self.messages.append(message)
        self.recorder.message(step, message)

    def _error(self, record: dict[str, Any]) -> None:
        self.recorder.emit(ErrorEvent, step=self.steps, error=record)

    def _end(self, status: RunStatus, final: dict[str, Any] | None) -> RunResult:
        total = self.clock() - self.start
        latency = {**self.latency, "total": total}
        self.recorder.emit(
            RunEnd, status=status, final=final, steps=self.steps, duration_s=total, latency=latency
        )
        _log.info("run end", run_id=self.run_id, status=status, steps=self.steps, total_s=total)
        return RunResult(
            run_id=self.run_id,
            status=status,
            final=final,
            messages=self.messages,
            steps=self.steps,
            trace_path=self.path,
            latency=latency,
            events=self.recorder.events,
        )


def _assistant_message(reply: PlannerReply) -> Message:
    content: list[Block] = []
    if reply.text:
        content.append(TextBlock(text=reply.text))
    content.extend(reply.tool_calls)
    if not content:
        # The API rejects an empty assistant turn; a final answer without text is shown as JSON.
        content.append(TextBlock(text=json.dumps(reply.final, sort_keys=True)))
    return Message(role="assistant", content=content)


def _result_block(call: ToolUseBlock, outcome: ToolOutcome) -> ToolResultBlock:
    if outcome.error is not None:
        text = f"error ({outcome.error.get('kind', 'unknown')}): {outcome.error.get('message', '')}"
        return ToolResultBlock(tool_use_id=call.id, content=text, is_error=True)
    # content stays empty: to_anthropic() renders the output as JSON only when a model needs it.
    return ToolResultBlock(tool_use_id=call.id, output=outcome.output)


def _not_run(reason: AgentKitError, call: ToolUseBlock) -> dict[str, Any]:
    record = reason.to_record()
    return {**record, "message": f"tool '{call.name}' not run: {record['message']}"}
