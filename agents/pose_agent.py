"""PoseAgent: the closed loop over profiling, ranking, estimation, verification and fallback.

``PoseAgent(...).run(pair)`` builds the typed tools, drives the agentkit loop with a
:class:`~agents.orchestrator.PoseAgentPlanner`, writes a JSONL trace and returns an
:class:`AgentResult`. Nothing a pair does (missing or corrupt images, a failing estimator, a tool
that overruns its limit) escapes as an exception: it becomes a failure status with a reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from agentkit.executor import LiveExecutor
from agentkit.loop import AgentLoop, LoopLimits
from agentkit.messages import Message
from agentkit.tool import Tool, ToolRegistry
from agents.orchestrator import PoseAgentPlanner
from policies.fallback import FallbackConfig
from policies.route import RoutePlanner
from tools.core.metrics import FAILURE_ERROR_DEG, pose_errors
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose
from tools.estimators.registry import create_estimator
from tools.estimators.tool import EstimateTool

TRACE_PACKAGES = (
    "poseagent",
    "torch",
    "kornia",
    "opencv-contrib-python-headless",
    "poselib",
    "xgboost-cpu",
    "pydantic",
    "numpy",
)


class ExecutedSummary(BaseModel):
    model_config = ConfigDict(frozen=True)

    estimator: str
    status: str
    message: str = ""
    e_R_hat: float | None = None
    e_t_hat: float | None = None


class AgentResult(BaseModel):
    """The answer for one pair, with everything needed to see why.

    ``e_R``/``e_t`` (degrees) are filled when the pair has ground truth, for evaluation only.
    """

    model_config = ConfigDict(frozen=True)

    pair_id: str
    status: str
    reason: str
    cam1_from_cam0: RelativePose | None = None
    estimator: str | None = None
    route: list[str] = Field(default_factory=list)
    executed: list[ExecutedSummary] = Field(default_factory=list)
    decision: str | None = None
    latency_s: dict[str, float] = Field(default_factory=dict)
    trace_path: str | None = None
    e_R: float | None = None
    e_t: float | None = None

    @classmethod
    def failure(
        cls,
        pair: ImagePair,
        reason: str,
        *,
        latency_s: dict[str, float] | None = None,
        trace_path: str | None = None,
    ) -> AgentResult:
        """A run without an answer: failures score 180° when the pair has ground truth
        (never dropped from an evaluation)."""
        failed = FAILURE_ERROR_DEG if pair.cam1_from_cam0 is not None else None
        return cls(
            pair_id=pair.pair_id,
            status="failed",
            reason=reason,
            latency_s=latency_s or {},
            trace_path=trace_path,
            e_R=failed,
            e_t=failed,
        )


class PoseAgent:
    """Runs the PoseAgent loop on image pairs.

    ``estimators``: candidate names (unavailable ones are dropped, and said so in the trace);
    ``route_planner``: orders them per pair; ``profile_tool``/``verify_tool``: typed tools named
    ``profile_pair`` / ``verify_*`` (None skips the step); ``policy``: thresholds and budget.
    """

    def __init__(
        self,
        route_planner: RoutePlanner,
        estimators: Sequence[str],
        *,
        profile_tool: Tool[Any, Any] | None = None,
        verify_tool: Tool[Any, Any] | None = None,
        policy: FallbackConfig | None = None,
        seed: int = 0,
        tool_time_limit_s: float | None = None,
        total_time_s: float | None = None,
    ) -> None:
        self.route_planner = route_planner
        self.policy = policy or FallbackConfig()
        self.seed = seed
        self.unavailable: dict[str, str] = {}
        tools: list[Tool[Any, Any]] = []
        for name in estimators:
            estimator = create_estimator(name)
            availability = estimator.availability()
            if not availability.available:
                self.unavailable[name] = availability.reason
                continue
            tools.append(EstimateTool(estimator))
        if not tools:
            raise ValueError(f"no estimator is available: {self.unavailable}")
        self.estimators = [tool.name.removeprefix("estimate_") for tool in tools]
        self.profile_tool = profile_tool
        self.verify_tool = verify_tool
        tools += [t for t in (profile_tool, verify_tool) if t is not None]
        self.registry = ToolRegistry(tools)
        self.executor = LiveExecutor(self.registry, time_limit_s=tool_time_limit_s)
        # profile + rank + K × (estimate + verify) + final, with room for error turns.
        self.limits = LoopLimits(max_steps=4 + 2 * self.policy.K, total_time_s=total_time_s)

    @classmethod
    def from_pretrained(
        cls,
        *,
        planner: str = "learned",
        verifier: str | None = "geometric",
        estimators: Sequence[str] | None = None,
        policy: FallbackConfig | None = None,
        seed: int = 0,
        tool_time_limit_s: float | None = 120.0,
        planner_options: dict[str, Any] | None = None,
    ) -> PoseAgent:
        """The agent with the shipped ranker and verifier (nothing is trained or downloaded).

        ``planner``: a name from :mod:`policies.registry` (``learned``, ``fixed``, ``random``,
        ``oracle``); ``verifier``: a name from :mod:`tools.verifiers.registry` or None (then the
        policy takes the first working candidate); ``estimators``: candidates (default: the
        registry's default set).
        """
        from agents.profiling_agent import ProfilePairTool
        from policies.registry import create_planner
        from tools.estimators.registry import DEFAULT_ESTIMATORS
        from tools.verifiers.registry import create_verifier

        return cls(
            create_planner(planner, **(planner_options or {})),
            list(estimators or DEFAULT_ESTIMATORS),
            profile_tool=ProfilePairTool(),
            verify_tool=create_verifier(verifier) if verifier else None,
            policy=policy,
            seed=seed,
            tool_time_limit_s=tool_time_limit_s,
        )

    def planner_for(self, pair: ImagePair) -> PoseAgentPlanner:
        pair_input = {
            "image0": str(pair.image0),
            "image1": str(pair.image1),
            "K0": pair.K0,
            "K1": pair.K1,
        }
        return PoseAgentPlanner(
            pair_input,
            self.estimators,
            self.route_planner,
            pair_id=pair.pair_id,
            profile_tool=self.profile_tool.name if self.profile_tool else None,
            verify_tool=self.verify_tool.name if self.verify_tool else None,
            policy=self.policy,
        )

    def run(self, pair: ImagePair, trace_path: str | Path | None = None) -> AgentResult:
        planner = self.planner_for(pair)
        loop = AgentLoop(
            planner,
            self.executor,
            self.limits,
            trace_path=trace_path,
            versions=TRACE_PACKAGES,
            config={"pair_id": pair.pair_id, "unavailable_estimators": self.unavailable},
        )
        message = Message.user(f"Estimate cam1_from_cam0 for pair {pair.pair_id}.")
        result = loop.run([message], seed=self.seed)
        return self._result(
            pair,
            result.status,
            result.final,
            result.latency,
            str(trace_path) if trace_path else None,
        )

    @staticmethod
    def _result(
        pair: ImagePair,
        status: str,
        final: dict[str, Any] | None,
        latency: dict[str, float],
        trace_path: str | None,
    ) -> AgentResult:
        if final is None:
            return AgentResult.failure(
                pair,
                f"the loop ended with status '{status}' before an answer",
                latency_s=latency,
                trace_path=trace_path,
            )
        pose_dict = final.get("cam1_from_cam0")
        pose = RelativePose.model_validate(pose_dict) if pose_dict else None
        errors: tuple[float | None, float | None] = (None, None)
        if pair.cam1_from_cam0 is not None:
            errors = pose_errors(pose, pair.cam1_from_cam0)
        return AgentResult(
            pair_id=pair.pair_id,
            status=final["status"],
            reason=final["reason"],
            cam1_from_cam0=pose,
            estimator=final["estimator"],
            route=final["route"],
            executed=[ExecutedSummary.model_validate(e) for e in final["executed"]],
            decision=final["decision"],
            latency_s=latency,
            trace_path=trace_path,
            e_R=errors[0],
            e_t=errors[1],
        )
