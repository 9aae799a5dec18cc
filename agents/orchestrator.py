"""The PoseAgent planner: profile → rank → estimate → verify → fallback policy → answer.

It drives the generic agentkit loop and is a pure function of the conversation: every turn it
rebuilds its state from the tool results so far (and the route it wrote into its own earlier
assistant text), so replaying recorded tool outputs reproduces every decision exactly.

Turn by turn:

1. ``profile_pair`` (when a profiling tool is configured);
2. the route planner orders the candidates → a ``rank`` decision; run ``estimate_<route[0]>``;
3. after each estimate: ``verify_*`` on that candidate (when a verifier is configured);
4. after each verification: the fallback policy decides ``accept`` / ``continue`` / ``fallback``
   (a recorded decision); ``continue`` runs the next estimator on the route.

Without a verifier the policy degrades to "first working candidate" (no predicted errors exist).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from agentkit.errors import PlannerOutputError
from agentkit.messages import Message, TextBlock, ToolResultBlock, ToolUseBlock, all_tool_results
from agentkit.planner import Decision, PlannerReply, make_tool_calls, next_step
from policies.fallback import FallbackConfig, PolicyDecision, VerifiedCandidate, decide
from policies.route import RouteContext, RoutePlanner

ESTIMATE_PREFIX = "estimate_"
PROFILE_TOOL = "profile_pair"
ROUTE_TEXT_KEY = "route"


@dataclass
class ExecutedCandidate:
    """One estimator's run as the planner reconstructs it from the conversation."""

    estimator: str
    candidate: dict[str, Any] | None
    error: str | None = None
    verification: dict[str, Any] | None = None
    verification_error: str | None = None

    @property
    def ok(self) -> bool:
        return self.candidate is not None and self.candidate.get("status") == "ok"

    def for_policy(self) -> VerifiedCandidate:
        v = self.verification or {}
        return VerifiedCandidate(
            estimator=self.estimator, ok=self.ok, e_R_hat=v.get("e_R_hat"), e_t_hat=v.get("e_t_hat")
        )


@dataclass
class AgentState:
    profile: dict[str, Any] | None = None
    profile_error: str | None = None
    route: list[str] | None = None
    executed: list[ExecutedCandidate] = field(default_factory=list)


def _error_text(result: ToolResultBlock) -> str:
    if isinstance(result.content, str):
        return result.content
    return " ".join(b.text for b in result.content if isinstance(b, TextBlock))


class PoseAgentPlanner:
    """Composes a route planner, an optional verifier tool and the fallback policy."""

    name = "pose_agent"

    def __init__(
        self,
        pair_input: dict[str, Any],
        candidates: Sequence[str],
        route_planner: RoutePlanner,
        *,
        pair_id: str = "",
        profile_tool: str | None = PROFILE_TOOL,
        verify_tool: str | None = None,
        policy: FallbackConfig | None = None,
    ) -> None:
        if not candidates:
            raise ValueError("PoseAgentPlanner needs at least one candidate estimator")
        self.pair_input = dict(pair_input)
        self.pair_id = pair_id
        self.candidates = list(candidates)
        self.route_planner = route_planner
        self.profile_tool = profile_tool
        self.verify_tool = verify_tool
        self.policy = policy or FallbackConfig()

    def config(self) -> dict[str, Any]:
        return {
            "candidates": self.candidates,
            "route_planner": {"name": self.route_planner.name, **self.route_planner.config()},
            "profile_tool": self.profile_tool,
            "verify_tool": self.verify_tool,
            "policy": self.policy.model_dump(),
        }

    # ---- state -----------------------------------------------------------------------------

    def _state(self, messages: Sequence[Message]) -> AgentState:
        state = AgentState()
        for message in messages:
            if message.role != "assistant":
                continue
            for block in message.content:
                if isinstance(block, TextBlock) and block.text.startswith("{"):
                    payload = json.loads(block.text)
                    if ROUTE_TEXT_KEY in payload:
                        state.route = list(payload[ROUTE_TEXT_KEY])
        for call, result in all_tool_results(messages):
            error = _error_text(result) if result.is_error else None
            if call.name == self.profile_tool:
                state.profile, state.profile_error = result.output, error
            elif call.name.startswith(ESTIMATE_PREFIX):
                estimator = call.name.removeprefix(ESTIMATE_PREFIX)
                candidate = (result.output or {}).get("candidate") if not error else None
                state.executed.append(ExecutedCandidate(estimator, candidate, error))
            elif call.name == self.verify_tool and state.executed:
                state.executed[-1].verification = result.output
                state.executed[-1].verification_error = error
        return state

    # ---- turns -----------------------------------------------------------------------------

    def next(self, messages: Sequence[Message]) -> PlannerReply:
        step = next_step(messages)
        state = self._state(messages)
        if self.profile_tool and state.profile is None and state.profile_error is None:
            return PlannerReply(
                tool_calls=make_tool_calls(step, [(self.profile_tool, self.pair_input)])
            )
        if state.route is None:
            return self._rank(step, state)
        latest = state.executed[-1]
        if (
            self.verify_tool
            and latest.ok
            and latest.verification is None
            and latest.verification_error is None
        ):
            return PlannerReply(tool_calls=[self._verify_call(step, latest)])
        return self._decide(step, state)

    def _rank(self, step: int, state: AgentState) -> PlannerReply:
        features = dict((state.profile or {}).get("features", {}))
        images = [str(self.pair_input[k]) for k in ("image0", "image1") if k in self.pair_input]
        context = RouteContext(
            pair_id=self.pair_id, features=features, candidates=self.candidates, images=images
        )
        route = self.route_planner.plan(context)
        if not route.route:
            raise PlannerOutputError(
                "the route planner returned an empty route", planner=self.route_planner.name
            )
        decision = Decision(
            source="planner",
            name="rank",
            payload={
                "planner": self.route_planner.name,
                "scores": route.scores,
                "route": route.route,
                "dropped": route.dropped,
                "profile_error": state.profile_error,
                # Only when the planner has something to add: other planners' traces keep
                # exactly the payload they had.
                **({"details": route.details} if route.details else {}),
            },
            reason=route.reason,
        )
        return PlannerReply(
            tool_calls=[self._estimate_call(step, route.route[0])],
            text=json.dumps({ROUTE_TEXT_KEY: route.route}),
            decisions=[decision],
        )

    def _estimate_call(self, step: int, estimator: str) -> ToolUseBlock:
        return make_tool_calls(step, [(ESTIMATE_PREFIX + estimator, self.pair_input)])[0]

    def _verify_call(self, step: int, executed: ExecutedCandidate) -> ToolUseBlock:
        assert self.verify_tool is not None
        args = {**self.pair_input, "candidate": executed.candidate}
        return make_tool_calls(step, [(self.verify_tool, args)])[0]

    def _decide(self, step: int, state: AgentState) -> PlannerReply:
        assert state.route is not None
        remaining = len(state.route) - len(state.executed)
        if self.verify_tool:
            verified = [e.for_policy() for e in state.executed]
            decision = decide(verified, self.policy, remaining)
        else:
            decision = self._first_working(state, remaining)
        record = Decision(
            source="policy",
            name=decision.kind,
            payload={
                "step": decision.step,
                "chosen": decision.chosen,
                "candidates": [c.model_dump() for c in (e.for_policy() for e in state.executed)],
                "tau_R": self.policy.tau_R,
                "tau_t": self.policy.tau_t,
                "K": self.policy.K,
                "remaining": remaining,
                "verifier": self.verify_tool,
            },
            reason=decision.reason,
        )
        if decision.kind == "continue":
            next_estimator = state.route[len(state.executed)]
            return PlannerReply(
                tool_calls=[self._estimate_call(step, next_estimator)], decisions=[record]
            )
        return PlannerReply(final=self._final(state, decision), decisions=[record])

    def _first_working(self, state: AgentState, remaining: int) -> PolicyDecision:
        step = len(state.executed)
        if state.executed[-1].ok:
            return PolicyDecision(
                kind="accept",
                step=step,
                chosen=step - 1,
                reason="no verifier: first working candidate",
            )
        if step < self.policy.K and remaining > 0:
            return PolicyDecision(
                kind="continue",
                step=step,
                chosen=None,
                reason=f"{state.executed[-1].estimator} failed; next estimator",
            )
        return PolicyDecision(
            kind="fallback",
            step=step,
            chosen=0,
            reason="no verifier and no working candidate; returning rank-1",
        )

    def _final(self, state: AgentState, decision: PolicyDecision) -> dict[str, Any]:
        assert decision.chosen is not None
        chosen = state.executed[decision.chosen]
        pose = (chosen.candidate or {}).get("cam1_from_cam0") if chosen.ok else None
        executed = [
            {
                "estimator": e.estimator,
                "status": (e.candidate or {}).get("status", "error"),
                "message": e.error or (e.candidate or {}).get("message", ""),
                "e_R_hat": (e.verification or {}).get("e_R_hat"),
                "e_t_hat": (e.verification or {}).get("e_t_hat"),
            }
            for e in state.executed
        ]
        reason = decision.reason
        if pose is None:
            # The user-facing reason of a failure says what each estimator ran into, each
            # cause once (an unreadable image fails every estimator the same way).
            by_cause: dict[str, list[str]] = {}
            for e in executed:
                by_cause.setdefault(e["message"] or e["status"], []).append(e["estimator"])
            causes = "; ".join(f"{', '.join(names)}: {cause}" for cause, names in by_cause.items())
            reason = f"no estimator returned a pose ({causes})"
        return {
            "status": "ok" if pose is not None else "failed",
            "estimator": chosen.estimator,
            "cam1_from_cam0": pose,
            "decision": decision.kind,
            "reason": reason,
            "route": state.route,
            "executed": executed,
        }
