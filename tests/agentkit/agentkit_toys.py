"""Toy tools and planners for the agentkit tests (no cameras, no poses: agentkit is generic)."""

from __future__ import annotations

import time
from collections.abc import Sequence

from pydantic import BaseModel, Field

from agentkit.messages import Message, last_tool_results
from agentkit.planner import Decision, PlannerReply, make_tool_calls, next_step
from agentkit.tool import Tool, ToolContext, ToolRegistry


class AddInput(BaseModel):
    a: int = Field(description="first addend")
    b: int = Field(description="second addend")


class AddOutput(BaseModel):
    sum: int


class AddTool(Tool[AddInput, AddOutput]):
    input_model = AddInput
    output_model = AddOutput

    def run(self, args: AddInput, ctx: ToolContext) -> AddOutput:
        return AddOutput(sum=args.a + args.b)


class EchoInput(BaseModel):
    text: str


class EchoOutput(BaseModel):
    text: str
    call_id: str


class EchoTool(Tool[EchoInput, EchoOutput]):
    input_model = EchoInput
    output_model = EchoOutput

    def run(self, args: EchoInput, ctx: ToolContext) -> EchoOutput:
        return EchoOutput(text=args.text, call_id=ctx.call_id)


class SleepInput(BaseModel):
    seconds: float


class SleepTool(Tool[SleepInput, EchoOutput]):
    input_model = SleepInput
    output_model = EchoOutput

    def run(self, args: SleepInput, ctx: ToolContext) -> EchoOutput:
        time.sleep(args.seconds)
        return EchoOutput(text="slept", call_id=ctx.call_id)


class BoomTool(Tool[EchoInput, EchoOutput]):
    input_model = EchoInput
    output_model = EchoOutput

    def run(self, args: EchoInput, ctx: ToolContext) -> EchoOutput:
        raise ZeroDivisionError(f"boom: {args.text}")


class WrongOutputTool(Tool[EchoInput, EchoOutput]):
    input_model = EchoInput
    output_model = EchoOutput

    def run(self, args: EchoInput, ctx: ToolContext) -> EchoOutput:
        return AddOutput(sum=1)  # type: ignore[return-value]  # the bug under test


def toy_registry() -> ToolRegistry:
    return ToolRegistry(
        [
            AddTool("add", "Add two integers."),
            EchoTool("echo", "Return the text it is given."),
            SleepTool("sleep", "Sleep, then answer."),
            BoomTool("boom", "Always raises."),
            WrongOutputTool("wrong_output", "Returns the wrong output model."),
        ]
    )


def user(text: str) -> list[Message]:
    return [Message.user(text)]


class FakeClock:
    """A clock that advances by ``tick`` seconds each time it is read: deterministic timings."""

    def __init__(self, tick: float = 0.001) -> None:
        self.now = 0.0
        self.tick = tick

    def __call__(self) -> float:
        self.now += self.tick
        return self.now


class SumUntilPlanner:
    """Adds ``increment`` to a running total until it reaches ``target``, then answers.

    Reads the previous result from the conversation (no state of its own) and records a policy
    decision each turn: the kind of planner the loop is built for.
    """

    def __init__(self, target: int, increment: int = 1, name: str = "sum_until") -> None:
        self.name = name
        self.target = target
        self.increment = increment

    def config(self) -> dict[str, int]:
        return {"target": self.target, "increment": self.increment}

    def next(self, messages: Sequence[Message]) -> PlannerReply:
        results = last_tool_results(messages)
        total = results[0].output["sum"] if results and results[0].output else 0
        done = total >= self.target
        decision = Decision(
            source="policy",
            name="accept" if done else "continue",
            payload={"total": total, "target": self.target},
            reason=f"total {total} {'>=' if done else '<'} target {self.target}",
        )
        if done:
            return PlannerReply(final={"total": total}, decisions=[decision])
        calls = make_tool_calls(next_step(messages), [("add", {"a": total, "b": self.increment})])
        return PlannerReply(tool_calls=calls, decisions=[decision])
