"""A scripted planner drives the generic loop over real estimator tools (issue 2's done-when)."""

from collections.abc import Sequence
from pathlib import Path

from agentkit.executor import LiveExecutor
from agentkit.loop import AgentLoop
from agentkit.messages import Message, last_tool_results
from agentkit.planner import PlannerReply, ScriptedPlanner, make_tool_calls
from agentkit.replay import replay
from agentkit.tool import ToolRegistry
from agentkit.trace import read_trace
from tools.core.dataset import load_dataset
from tools.estimators.tool import estimator_tools


def test_scripted_planner_over_real_estimators(sample_dir: Path, tmp_path: Path) -> None:
    pair = load_dataset(sample_dir).pairs[0]
    args = {"image0": str(pair.image0), "image1": str(pair.image1), "K0": pair.K0, "K1": pair.K1}

    def first(messages: Sequence[Message]) -> PlannerReply:
        return PlannerReply(
            tool_calls=make_tool_calls(
                1, [("estimate_sift", args), ("estimate_orb_teblid", {"bad": 1})]
            )
        )

    def answer(messages: Sequence[Message]) -> PlannerReply:
        sift, bad = last_tool_results(messages)
        assert bad.is_error and "estimate_orb_teblid" in str(bad.content)
        assert sift.output is not None
        return PlannerReply(final={"candidate": sift.output["candidate"]})

    planner = ScriptedPlanner([first, answer], name="scripted_real")
    registry = ToolRegistry(estimator_tools(["sift", "orb_teblid"]))
    trace = tmp_path / "scripted.jsonl"
    result = AgentLoop(planner, LiveExecutor(registry), trace_path=trace).run(
        [Message.user("estimate")], seed=3
    )
    assert result.status == "final"
    assert result.final is not None and result.final["candidate"]["status"] == "ok"
    assert read_trace(trace).complete
    assert replay(trace, planner, strict=True).identical
