"""Overhead of the agentkit loop per tool call, against a no-op tool.

    .venv/bin/python benchmarks/bench_loop.py [--calls 2000] [--repeats 5]

Each row runs ``--calls`` tool calls ``--repeats`` times and reports the median microseconds per
call. "direct" calls ``tool.run`` with a ready input model; "LiveExecutor.execute" adds what the
executor does around it (jsonschema + pydantic input validation, output check, JSON dump); the
loop rows add planner turns, messages and trace events (written to a JSONL file, flushed per
event, when "trace" is on). The ratio is against "direct". Target: < 1 ms per call, trace on.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from pydantic import BaseModel

from agentkit.executor import LiveExecutor
from agentkit.loop import AgentLoop, LoopLimits
from agentkit.messages import Message, ToolUseBlock
from agentkit.planner import PlannerReply, make_tool_calls
from agentkit.tool import Tool, ToolContext, ToolRegistry


class NoOpInput(BaseModel):
    x: int


class NoOpOutput(BaseModel):
    x: int


class NoOpTool(Tool[NoOpInput, NoOpOutput]):
    input_model = NoOpInput
    output_model = NoOpOutput

    def run(self, args: NoOpInput, ctx: ToolContext) -> NoOpOutput:
        return NoOpOutput(x=args.x)


class FixedCallsPlanner:
    """Asks for ``calls_per_step`` no-op calls per turn until ``total_calls``, then answers.

    The step number comes from the conversation length (each turn adds two messages), so the
    planner costs O(1) per turn and the benchmark measures the loop, not the planner.
    """

    name = "fixed_calls"

    def __init__(self, total_calls: int, calls_per_step: int) -> None:
        self.total_calls = total_calls
        self.calls_per_step = calls_per_step

    def config(self) -> dict[str, int]:
        return {"total_calls": self.total_calls, "calls_per_step": self.calls_per_step}

    def next(self, messages: Sequence[Message]) -> PlannerReply:
        step = (len(messages) - 1) // 2 + 1
        done = (step - 1) * self.calls_per_step
        if done >= self.total_calls:
            return PlannerReply(final={"calls": done})
        count = min(self.calls_per_step, self.total_calls - done)
        calls = [("noop", {"x": done + i}) for i in range(count)]
        return PlannerReply(tool_calls=make_tool_calls(step, calls))


def median_us_per_call(run: Callable[[], None], calls: int, repeats: int) -> float:
    run()  # warm-up: pydantic/jsonschema caches, file system
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times) / calls * 1e6


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000, help="tool calls per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="measurements per row")
    args = parser.parse_args(argv)
    calls: int = args.calls
    tool = NoOpTool("noop", "Return the input.")
    registry = ToolRegistry([tool])
    ctx = ToolContext()

    def direct() -> None:
        for i in range(calls):
            tool.run(NoOpInput(x=i), ctx)

    executor = LiveExecutor(registry)
    blocks = [ToolUseBlock(id=f"call_{i}", name="noop", input={"x": i}) for i in range(calls)]

    def validated() -> None:
        for block in blocks:
            executor.execute(block, ctx)

    rows: list[tuple[str, float]] = [
        ("direct `tool.run`", median_us_per_call(direct, calls, args.repeats)),
        (
            "`LiveExecutor.execute` (validation, no loop)",
            median_us_per_call(validated, calls, args.repeats),
        ),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for per_step in (1, 10):
            for trace in (False, True):
                trace_path = Path(tmp) / "bench.jsonl" if trace else None
                loop = AgentLoop(
                    FixedCallsPlanner(calls, per_step),
                    LiveExecutor(registry),
                    LoopLimits(max_steps=calls // per_step + 2),
                    trace_path=trace_path,
                )

                def in_loop(loop: AgentLoop = loop) -> None:
                    result = loop.run([Message.user("go")])
                    assert result.final == {"calls": calls}, result.status

                label = f"loop, {per_step} call(s)/step, trace {'on' if trace else 'off'}"
                rows.append((label, median_us_per_call(in_loop, calls, args.repeats)))

    base = rows[0][1]
    print(f"agentkit loop overhead: {calls} no-op calls, median of {args.repeats} runs")
    print(f"python {sys.version.split()[0]}; `python benchmarks/bench_loop.py --calls {calls}`\n")
    print("| configuration | µs per call | × direct |")
    print("|---|---:|---:|")
    for label, us in rows:
        print(f"| {label} | {us:.1f} | {us / base:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
