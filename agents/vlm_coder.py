"""The VLM coding agent: a model writes and runs Python in a sandbox to estimate the pose.

It is an LLM tool loop over agentkit: :class:`VLMCoderPlanner` is the planner (each turn is one
model call; its ``tool_use`` blocks become the loop's tool calls), and the one client-side tool is
``run_python`` (:class:`RunPythonTool`, backed by :class:`agents.sandbox.Sandbox` holding only the
pair's two images). The model is told to detect and match features, estimate the essential
matrix, decompose it and answer ``{"R": 3x3, "t": 3}`` (identity and zero on failure); that answer
is parsed into a :class:`~tools.core.candidate.PoseCandidate`. Limits: ``max_turns`` model calls
and a total wall time per pair. Every call's usage and cost is a recorded ``llm_call`` decision.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.executor import LiveExecutor
from agentkit.loop import AgentLoop, LoopLimits
from agentkit.messages import Block, Message, TextBlock, ToolUseBlock
from agentkit.planner import Decision, PlannerReply, next_step
from agentkit.tool import Tool, ToolContext, ToolRegistry
from agents.pose_agent import TRACE_PACKAGES, AgentResult, ExecutedSummary
from agents.sandbox import Sandbox, SandboxLimits, SandboxResult
from agents.vlm.client import VLMCallError, VLMClient, VLMResponse
from prompts import render
from tools.core.candidate import PoseCandidate
from tools.core.metrics import pose_errors
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose, is_rotation, project_to_rotation

ESTIMATOR_NAME = "vlm_coder"
TOOL_NAME = "run_python"
# Rotations the model types by hand carry rounding: projected to SO(3) when this close.
_ROTATION_SLACK = 0.05


# ---- the tool -------------------------------------------------------------------------------


class RunPythonInput(BaseModel):
    """Arguments of ``run_python``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    code: str = Field(description="a complete, self-contained Python 3 program to run")


class RunPythonTool(Tool[RunPythonInput, SandboxResult]):
    """``run_python``: one fresh sandboxed process per call (see :mod:`agents.sandbox`)."""

    input_model: ClassVar[type[BaseModel]] = RunPythonInput
    output_model: ClassVar[type[BaseModel]] = SandboxResult

    def __init__(self, sandbox: Sandbox) -> None:
        names = ", ".join(sandbox.files)
        super().__init__(
            TOOL_NAME,
            "Run a self-contained Python 3 program (numpy and OpenCV installed) in a fresh "
            f"sandbox folder holding only {names}; no network, nothing persists between calls. "
            "Returns exit_code, stdout and stderr (truncated), and whether a limit stopped it.",
        )
        self.sandbox = sandbox

    def run(self, args: RunPythonInput, ctx: ToolContext) -> SandboxResult:
        return self.sandbox.run(args.code)


# ---- parsing the answer ---------------------------------------------------------------------


class PoseAnswerError(ValueError):
    """The final text is not a usable ``{"R", "t"}`` answer."""


def parse_pose_answer(text: str) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) from the model's final text: the last JSON object holding ``R`` and ``t``."""
    candidates = re.findall(r"\{.*\}", text, flags=re.DOTALL)
    for chunk in candidates:
        # The greedy match may span prose between two objects: try it, then each '{' start.
        for start in [0, *(m.start() for m in re.finditer(r"\{", chunk))]:
            try:
                payload = json.loads(chunk[start:])
            except json.JSONDecodeError:
                continue
            if isinstance(payload, dict) and "R" in payload and "t" in payload:
                return _pose_arrays(payload["R"], payload["t"])
    raise PoseAnswerError('no JSON object with "R" and "t" in the answer')


def _pose_arrays(R_raw: Any, t_raw: Any) -> tuple[np.ndarray, np.ndarray]:
    try:
        R = np.asarray(R_raw, dtype=np.float64)
        t = np.asarray(t_raw, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise PoseAnswerError(f"R and t must be numbers: {e}") from e
    if R.shape != (3, 3) or t.shape != (3,):
        raise PoseAnswerError(f"R must be 3x3 and t 3x1, got {R.shape} and {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise PoseAnswerError("R and t must be finite")
    return R, t


def answer_to_candidate(R: np.ndarray, t: np.ndarray, message: str = "") -> PoseCandidate:
    """The answer as a pose candidate: identity/zero (the agreed failure answer) → failed."""
    if np.linalg.norm(t) < 1e-9:
        return PoseCandidate(
            estimator=ESTIMATOR_NAME,
            status="failed",
            message="the model answered identity/zero (it could not estimate the pose)",
        )
    if not is_rotation(R, tol=_ROTATION_SLACK):
        return PoseCandidate(
            estimator=ESTIMATOR_NAME, status="failed", message="R is not a rotation matrix"
        )
    pose = RelativePose.from_Rt(project_to_rotation(R), t / np.linalg.norm(t))
    return PoseCandidate(
        estimator=ESTIMATOR_NAME, status="ok", cam1_from_cam0=pose, message=message
    )


# ---- the planner ----------------------------------------------------------------------------


class VLMCoderPlanner:
    """Each turn: send the conversation to the model; tool calls run, text is the answer.

    ``system`` is the rendered system prompt; ``tools`` the tool specs offered; on the last of
    ``max_turns`` turns the model is told to answer and tool use is switched off.
    """

    name = "vlm_coder"

    def __init__(
        self,
        client: VLMClient,
        system: str,
        tools: Sequence[dict[str, Any]],
        max_turns: int,
    ) -> None:
        self.client = client
        self.system = system
        self.tools = list(tools)
        self.max_turns = max_turns

    def config(self) -> dict[str, Any]:
        return {
            "client": self.client.config.record(),
            "transport": self.client.transport.name,
            "tools": [t["name"] for t in self.tools],
            "max_turns": self.max_turns,
        }

    def next(self, messages: Sequence[Message]) -> PlannerReply:
        step = next_step(messages)
        last_turn = step >= self.max_turns
        request_messages = list(messages)
        if last_turn:
            # Added to the request only (the loop's conversation has no free user turns); the
            # llm_call decision records that it was sent.
            nudge = TextBlock(text=render("vlm_coder_last_turn.j2"))
            last = request_messages[-1]
            request_messages[-1] = Message(role=last.role, content=[*last.content, nudge])
        try:
            response = self.client.complete(
                system=self.system,
                messages=request_messages,
                tools=self.tools,
                tool_choice={"type": "none"} if last_turn else None,
            )
        except VLMCallError as e:
            decision = Decision(
                source="planner", name="llm_call", payload={"step": step, **e.record()}
            )
            return PlannerReply(
                final=_failed_final(f"VLM call failed: {e.message}"),
                decisions=[decision, _answer_decision("failed", e.message)],
            )
        call = Decision(
            source="planner",
            name="llm_call",
            payload={"step": step, "last_turn": last_turn, **response.record()},
            reason=f"stop_reason={response.stop_reason}",
        )
        tool_calls = [b for b in response.content if isinstance(b, ToolUseBlock)]
        if tool_calls and not last_turn:
            return PlannerReply(tool_calls=tool_calls, text=response.text or None, decisions=[call])
        final = self._final(response)
        return PlannerReply(
            final=final,
            text=response.text or None,
            decisions=[call, _answer_decision(final["status"], final["reason"])],
        )

    @staticmethod
    def _final(response: VLMResponse) -> dict[str, Any]:
        if response.refused:
            return _failed_final("the model refused (stop_reason=refusal)")
        try:
            R, t = parse_pose_answer(response.text)
        except PoseAnswerError as e:
            return _failed_final(f"unusable answer: {e}")
        candidate = answer_to_candidate(R, t, "answered by the model")
        reason = "the model answered a pose" if candidate.ok else candidate.message
        return {
            "status": "ok" if candidate.ok else "failed",
            "reason": reason,
            "candidate": candidate.model_dump(mode="json"),
            "answer": {"R": R.tolist(), "t": t.tolist()},
        }


def _failed_final(reason: str) -> dict[str, Any]:
    candidate = PoseCandidate(estimator=ESTIMATOR_NAME, status="failed", message=reason)
    return {"status": "failed", "reason": reason, "candidate": candidate.model_dump(mode="json")}


def _answer_decision(status: str, reason: str) -> Decision:
    return Decision(source="planner", name="answer", payload={"status": status}, reason=reason)


# ---- the agent ------------------------------------------------------------------------------


@dataclass(frozen=True)
class CoderConfig:
    """Per-pair limits of the coding agent and of each sandboxed call."""

    max_turns: int = 8
    total_time_s: float = 600.0
    sandbox: SandboxLimits = field(default_factory=SandboxLimits)

    def record(self) -> dict[str, Any]:
        return {
            "max_turns": self.max_turns,
            "total_time_s": self.total_time_s,
            "sandbox": {
                "wall_time_s": self.sandbox.wall_time_s,
                "cpu_time_s": self.sandbox.cpu_time_s,
                "memory_bytes": self.sandbox.memory_bytes,
                "max_output_bytes": self.sandbox.max_output_bytes,
                "max_processes": self.sandbox.max_processes,
            },
        }


class VLMCoder:
    """Runs the coding agent on pairs; results have PoseAgent's shape (same tables)."""

    def __init__(self, client: VLMClient, config: CoderConfig | None = None) -> None:
        self.client = client
        self.config = config or CoderConfig()

    def run(self, pair: ImagePair, trace_path: str | Path | None = None) -> AgentResult:
        config = self.config
        names = {
            "image0": "image0" + Path(pair.image0).suffix.lower(),
            "image1": "image1" + Path(pair.image1).suffix.lower(),
        }
        sandbox = Sandbox(
            {names["image0"]: pair.image0, names["image1"]: pair.image1}, config.sandbox
        )
        tool = RunPythonTool(sandbox)
        registry = ToolRegistry([tool])
        # The sandbox enforces its own wall limit; the executor's is a backstop above it.
        executor = LiveExecutor(registry, time_limit_s=config.sandbox.wall_time_s + 30.0)
        system = render(
            "vlm_coder_system.j2",
            max_output_bytes=config.sandbox.max_output_bytes,
            image0_name=names["image0"],
            image1_name=names["image1"],
            cpu_time_s=config.sandbox.cpu_time_s,
            wall_time_s=f"{config.sandbox.wall_time_s:g}",
            memory_mib=config.sandbox.memory_bytes // 1024**2,
            max_turns=config.max_turns,
        )
        planner = VLMCoderPlanner(self.client, system, registry.specs(), config.max_turns)
        loop = AgentLoop(
            planner,
            executor,
            LoopLimits(max_steps=config.max_turns, total_time_s=config.total_time_s),
            trace_path=trace_path,
            versions=TRACE_PACKAGES,
            config={
                "pair_id": pair.pair_id,
                "baseline": "vlm-coder",
                "coder": config.record(),
                "sandbox_isolation": sandbox.isolation,
            },
        )
        try:
            first = self._first_message(pair, names)
        except Exception as e:  # an unreadable image: a failure row, not a traceback
            return _failed_result(pair, f"cannot prepare the prompt: {e}", {}, trace_path)
        result = loop.run([first], seed=0)
        final = result.final
        if final is None:
            reason = f"the loop ended with status '{result.status}' before an answer"
            return _failed_result(pair, reason, result.latency, trace_path)
        candidate = PoseCandidate.model_validate(final["candidate"])
        errors: tuple[float | None, float | None] = (None, None)
        if pair.cam1_from_cam0 is not None:
            errors = pose_errors(candidate.cam1_from_cam0, pair.cam1_from_cam0)
        return AgentResult(
            pair_id=pair.pair_id,
            status=final["status"],
            reason=final["reason"],
            cam1_from_cam0=candidate.cam1_from_cam0,
            estimator=ESTIMATOR_NAME,
            route=[ESTIMATOR_NAME],
            executed=[
                ExecutedSummary(
                    estimator=ESTIMATOR_NAME, status=candidate.status, message=candidate.message
                )
            ],
            decision="answer",
            latency_s=result.latency,
            trace_path=str(trace_path) if trace_path else None,
            e_R=errors[0],
            e_t=errors[1],
        )

    def _first_message(self, pair: ImagePair, names: dict[str, str]) -> Message:
        block0, sent0 = self.client.image(pair.image0)
        block1, sent1 = self.client.image(pair.image1)
        text = render(
            "vlm_coder_user.j2",
            pair_id=pair.pair_id,
            long_side=self.client.config.image_long_side,
            image0_name=names["image0"],
            image1_name=names["image1"],
            width0=sent0.original_width,
            height0=sent0.original_height,
            width1=sent1.original_width,
            height1=sent1.original_height,
            K0=json.dumps(pair.K0),
            K1=json.dumps(pair.K1),
        )
        content: list[Block] = [block0, block1, TextBlock(text=text)]
        return Message(role="user", content=content)


def _failed_result(
    pair: ImagePair, reason: str, latency: dict[str, float], trace_path: str | Path | None
) -> AgentResult:
    result = AgentResult(
        pair_id=pair.pair_id,
        status="failed",
        reason=reason,
        estimator=ESTIMATOR_NAME,
        route=[ESTIMATOR_NAME],
        executed=[ExecutedSummary(estimator=ESTIMATOR_NAME, status="failed", message=reason)],
        latency_s=latency,
        trace_path=str(trace_path) if trace_path else None,
    )
    if pair.cam1_from_cam0 is not None:
        e_R, e_t = pose_errors(None, pair.cam1_from_cam0)  # a failure scores as the worst error
        result = result.model_copy(update={"e_R": e_R, "e_t": e_t})
    return result


__all__ = [
    "CoderConfig",
    "RunPythonTool",
    "VLMCoder",
    "VLMCoderPlanner",
    "answer_to_candidate",
    "parse_pose_answer",
]
