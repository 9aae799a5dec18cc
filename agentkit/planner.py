"""Planners: whatever decides the next tool calls (a language model, a ranker, a script).

A planner sees the whole conversation so far and answers with a :class:`PlannerReply`: either tool
calls to run, or a final JSON answer, plus the :class:`Decision` records that explain why. The
loop records decisions in the trace verbatim, so a learned ranker records its scores and route,
and a policy records accept/reject with its thresholds; audit recomputes them from there.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, Protocol, TypeAlias, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field, model_validator

from agentkit.errors import PlannerOutputError
from agentkit.messages import Message, ToolUseBlock, step_index


class Decision(BaseModel):
    """One recorded choice and why it was made.

    ``source`` says who decided: the ``planner`` (e.g. a ranker: ``name="rank"``, payload with
    scores and the route) or a ``policy`` (e.g. ``name="accept"``, payload with the predicted
    errors and the thresholds they were compared to). ``payload`` must be JSON-serialisable.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    source: Literal["planner", "policy"]
    name: str
    payload: dict[str, Any] = Field(default_factory=dict)
    reason: str = ""


class PlannerReply(BaseModel):
    """What a planner answers for one turn: tool calls XOR a final answer.

    ``final`` is the run's answer as JSON (the loop ends); ``text`` is free text shown to a model
    in the conversation (e.g. its reasoning); ``decisions`` land in the trace before the calls.
    Constructing a reply with both tool calls and a final answer, or neither, raises
    :class:`PlannerOutputError`, as do two calls sharing an id.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    tool_calls: list[ToolUseBlock] = Field(default_factory=list)
    final: dict[str, Any] | None = None
    text: str | None = None
    decisions: list[Decision] = Field(default_factory=list)

    @model_validator(mode="after")
    def _calls_xor_final(self) -> PlannerReply:
        # PlannerOutputError is not a ValueError, so pydantic lets it through unwrapped: callers
        # catch one error kind whether the reply came from a model's JSON or from Python.
        if self.tool_calls and self.final is not None:
            raise PlannerOutputError(
                "planner reply has both tool calls and a final answer",
                calls=[c.name for c in self.tool_calls],
            )
        if not self.tool_calls and self.final is None:
            raise PlannerOutputError("planner reply has neither tool calls nor a final answer")
        ids = [c.id for c in self.tool_calls]
        if len(set(ids)) != len(ids):
            raise PlannerOutputError("planner reply reuses a tool-use id", ids=ids)
        return self


@runtime_checkable
class Planner(Protocol):
    """Anything that picks the next step from the conversation so far.

    ``name`` and ``config()`` are recorded in the trace's run_start (config must be JSON). A planner
    should be a pure function of the messages (and its config): that is what makes replay with
    recorded tool outputs reproduce the run. Raise :class:`PlannerOutputError` for output that
    cannot be understood; the loop then ends the run with status ``"error"``.
    """

    name: str

    def config(self) -> dict[str, Any]: ...

    def next(self, messages: Sequence[Message]) -> PlannerReply: ...


# ---- helpers for building replies with deterministic ids --------------------------------------


def tool_call_id(step: int, index: int) -> str:
    """The deterministic id of the ``index``-th call of planner turn ``step`` (1-based turns)."""
    return f"call_{step}_{index}"


def make_tool_calls(
    step: int, calls: Sequence[tuple[str, Mapping[str, Any]]]
) -> list[ToolUseBlock]:
    """Tool-use blocks for ``(name, input)`` pairs, with ids ``call_{step}_{i}`` (never random)."""
    return [
        ToolUseBlock(id=tool_call_id(step, i), name=name, input=dict(args))
        for i, (name, args) in enumerate(calls)
    ]


def next_step(messages: Sequence[Message]) -> int:
    """The 1-based number of the turn a planner is answering (the loop numbers steps the same)."""
    return step_index(messages) + 1


# ---- ScriptedPlanner: the fake used by tests and benchmarks ----------------------------------

ScriptFunction: TypeAlias = Callable[[Sequence[Message]], PlannerReply]
ScriptStep: TypeAlias = PlannerReply | ScriptFunction


class ScriptedPlanner:
    """A planner driven by a script, for tests: no model, fully deterministic.

    Built either from one function ``(messages) -> PlannerReply`` called every turn, or from a
    list of steps, where step ``k`` answers turn ``k`` (counted from the assistant messages so far,
    so the planner holds no state and can be reused for replay). A step is a fixed reply or a
    function of the messages, e.g. one that reads :func:`agentkit.messages.last_tool_results`.
    Running past the end of the list raises :class:`PlannerOutputError`.
    """

    def __init__(
        self,
        script: ScriptFunction | Sequence[ScriptStep],
        name: str = "scripted",
        config: Mapping[str, Any] | None = None,
    ) -> None:
        self.name = name
        self._config = dict(config or {})
        self._function: ScriptFunction | None = None
        self._steps: list[ScriptStep] = []
        if callable(script):
            self._function = script
        else:
            self._steps = list(script)

    def config(self) -> dict[str, Any]:
        mode = "function" if self._function is not None else f"{len(self._steps)} steps"
        return {"script": mode, **self._config}

    def next(self, messages: Sequence[Message]) -> PlannerReply:
        if self._function is not None:
            return self._function(messages)
        turn = step_index(messages)
        if turn >= len(self._steps):
            raise PlannerOutputError(
                f"scripted planner '{self.name}' has {len(self._steps)} steps, asked for step "
                f"{turn + 1}"
            )
        step = self._steps[turn]
        return step if isinstance(step, PlannerReply) else step(messages)
