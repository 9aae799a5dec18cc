"""Exact and counterfactual replay of PoseAgent traces, and policy sweeps over the tables.

- :func:`replay_trace`: rebuild the recorded run's planner from its ``run_start`` (candidates,
  route planner, verifier, policy) and re-run the agentkit loop on the recorded tool outputs.
  With nothing changed it is an *exact* replay, which must reproduce every decision. With another
  route planner or policy (``K``, ``tau_R``, ``tau_t``) it is *counterfactual*: calls the recording
  never made (an estimator the run did not reach) go to a :class:`TableExecutor`.
- :func:`simulate_policy`: the lightweight path. It re-runs only the route and the fallback
  policy (:func:`policies.fallback.decide`, the function the planner itself calls) over recorded
  or tabled candidates, without the message loop: this is what makes 1,000 replays take well
  under a second, and what :func:`sweep_policy` runs per (pair, configuration).

The simulation mirrors :class:`agents.orchestrator.PoseAgentPlanner` step for step; a test
checks that both agree on real traces, so the fast path cannot silently drift from the planner.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agentkit.loop import LoopLimits
from agentkit.replay import Divergence, ReplayReport, replay
from agentkit.trace import RunStart, TraceEvent, read_trace
from agents.orchestrator import PoseAgentPlanner
from policies.fallback import FallbackConfig, VerifiedCandidate, decide
from policies.route import RouteContext, RoutePlanner
from poseagent.traces.run import RunSummary, summarize_run
from poseagent.traces.tables import TableExecutor
from poseagent.traces.truth import GroundTruth
from tools.core.metrics import FAILURE_ERROR_DEG, summarize_errors

# ---- rebuilding the recorded planner ----------------------------------------------------------


def route_planner_from_config(config: Mapping[str, Any]) -> RoutePlanner:
    """The route planner a trace recorded (``planner_config["route_planner"]``).

    Fixed and random orders are rebuilt from their config; the learned ranker is loaded from the
    recorded model path (the shipped model when that path is gone). The oracle needs its tables:
    pass it explicitly.
    """
    name = config.get("name")
    if name == "fixed_order":
        from policies.fixed_order import FixedOrderPlanner

        return FixedOrderPlanner(list(config["order"]))
    if name == "random":
        from policies.random_order import RandomPlanner

        return RandomPlanner(seed=int(config.get("seed", 0)))
    if name == "learned_ranker":
        from policies.learned_ranker import LearnedRanker

        model = config.get("model")
        path = Path(model) if model and Path(model).exists() else None
        return LearnedRanker.from_pretrained(path, unseen=config.get("unseen", "last"))
    raise ValueError(
        f"cannot rebuild route planner {name!r} from its recorded config: pass one explicitly "
        "(e.g. --planner with the options it needs)"
    )


def planner_from_trace(
    summary: RunSummary,
    *,
    route_planner: RoutePlanner | None = None,
    policy: FallbackConfig | None = None,
) -> PoseAgentPlanner:
    """The :class:`PoseAgentPlanner` that produced ``summary``, optionally with another route
    planner or policy (a counterfactual)."""
    config = summary.planner_config
    if summary.pair_input is None:
        raise ValueError(f"trace {summary.path} holds no tool call to take the pair's input from")
    return PoseAgentPlanner(
        summary.pair_input,
        list(config["candidates"]),
        route_planner or route_planner_from_config(config.get("route_planner", {})),
        pair_id=summary.pair_id,
        profile_tool=config.get("profile_tool"),
        verify_tool=config.get("verify_tool"),
        policy=policy or FallbackConfig(**config.get("policy", {})),
    )


def policy_with(
    summary: RunSummary,
    *,
    K: int | None = None,
    tau_R: float | None = None,
    tau_t: float | None = None,
) -> FallbackConfig:
    """The trace's policy with the given fields replaced (validated: a ``K`` of 0 or a
    negative threshold raises :class:`pydantic.ValidationError`)."""
    base = FallbackConfig(**summary.policy_config)
    changes = {k: v for k, v in {"K": K, "tau_R": tau_R, "tau_t": tau_t}.items() if v is not None}
    return FallbackConfig(**{**base.model_dump(), **changes}) if changes else base


# ---- loop replay --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """What a run (recorded or replayed) ended with, for comparison."""

    route: list[str]
    decisions: list[str]
    estimator: str | None
    executed: list[str]
    status: str
    e_R: float | None = None
    e_t: float | None = None

    @property
    def e_max(self) -> float | None:
        return None if self.e_R is None or self.e_t is None else max(self.e_R, self.e_t)

    def to_json(self) -> dict[str, Any]:
        return {
            "route": self.route,
            "decisions": self.decisions,
            "estimator": self.estimator,
            "executed": self.executed,
            "status": self.status,
            "e_R": self.e_R,
            "e_t": self.e_t,
            "e_max": self.e_max,
        }


def outcome_of(summary: RunSummary) -> Outcome:
    return Outcome(
        route=summary.route,
        decisions=[p.name for p in summary.policy],
        estimator=(summary.final or {}).get("estimator"),
        executed=[c.estimator for c in summary.candidates],
        status=summary.answer_status,
        e_R=summary.final_e_R,
        e_t=summary.final_e_t,
    )


@dataclass
class TraceReplay:
    """One replayed trace: exact or counterfactual, where it diverged, how the answer changed."""

    path: str
    pair_id: str
    mode: str
    report: ReplayReport
    recorded: Outcome
    replayed: Outcome

    @property
    def identical(self) -> bool:
        return self.report.identical

    @property
    def divergences(self) -> list[Divergence]:
        return self.report.divergences

    @property
    def first_divergence_step(self) -> int | None:
        return min((d.step for d in self.divergences), default=None)

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "pair_id": self.pair_id,
            "mode": self.mode,
            "identical": self.identical,
            "first_divergence_step": self.first_divergence_step,
            "divergences": [
                {"step": d.step, "what": d.what, "expected": d.expected, "actual": d.actual}
                for d in self.divergences
            ],
            "unrecorded_calls": [
                {"name": c["name"], "reason": c["reason"]} for c in self.report.unrecorded_calls
            ],
            "recorded": self.recorded.to_json(),
            "replayed": self.replayed.to_json(),
        }


def replay_trace(
    trace: str | Path | Sequence[TraceEvent],
    *,
    route_planner: RoutePlanner | None = None,
    policy: FallbackConfig | None = None,
    tables: TableExecutor | None = None,
    truth: GroundTruth | None = None,
) -> TraceReplay:
    """Replay one trace through the real planner and loop.

    Exact (no ``route_planner``, no ``policy``): strict, every call must be in the recording.
    Counterfactual: calls the recording lacks go to ``tables`` (bound to the trace's pair); with
    no tables they get a ``replay_mismatch`` error result, which the planner sees as a failed
    estimator, and are listed in the report's ``unrecorded_calls``.
    """
    if isinstance(trace, str | Path):
        path = str(trace)
        events: list[TraceEvent] = read_trace(trace).events
    else:
        path, events = "", list(trace)
    recorded = summarize_run(events, path=Path(path) if path else None)
    exact = route_planner is None and policy is None
    planner = planner_from_trace(recorded, route_planner=route_planner, policy=policy)
    start = events[0]
    assert isinstance(start, RunStart)
    limits = LoopLimits(**start.limits)
    if not exact:
        # The recorded step limit was sized for the recorded K: profile + rank + K × 2 + final.
        limits = LoopLimits(
            max_steps=max(limits.max_steps, 4 + 2 * planner.policy.K),
            total_time_s=limits.total_time_s,
            tool_time_s=limits.tool_time_s,
        )
    fallback = None if exact or tables is None else tables.for_pair(recorded.pair_id)
    report = replay(events, planner, strict=exact, fallback=fallback, limits=limits)
    replayed = summarize_run(report.result.events)
    if truth is not None and truth.annotate(recorded):
        truth.annotate(replayed)
    return TraceReplay(
        path=path,
        pair_id=recorded.pair_id,
        mode="exact" if exact else "counterfactual",
        report=report,
        recorded=outcome_of(recorded),
        replayed=outcome_of(replayed),
    )


def replay_summary(replays: Sequence[TraceReplay]) -> dict[str, Any]:
    """Counts over many replays, and the error summary before/after when truth is known."""
    scored = [r for r in replays if r.recorded.e_max is not None and r.replayed.e_max is not None]
    result: dict[str, Any] = {
        "traces": len(replays),
        "identical": sum(r.identical for r in replays),
        "decisions_changed": sum(r.recorded.decisions != r.replayed.decisions for r in replays),
        "answer_changed": sum(r.recorded.estimator != r.replayed.estimator for r in replays),
        "mean_executed_recorded": _mean([len(r.recorded.executed) for r in replays]),
        "mean_executed_replayed": _mean([len(r.replayed.executed) for r in replays]),
    }
    if scored:
        before = summarize_errors([_e(r.recorded) for r in scored])
        after = summarize_errors([_e(r.replayed) for r in scored])
        result["errors"] = {"pairs": len(scored), "recorded": before, "replayed": after}
        result["better"] = sum(_e(r.replayed) < _e(r.recorded) for r in scored)
        result["worse"] = sum(_e(r.replayed) > _e(r.recorded) for r in scored)
    return result


def _e(outcome: Outcome) -> float:
    e = outcome.e_max
    return FAILURE_ERROR_DEG if e is None or outcome.status != "ok" else e


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values) if values else 0.0


# ---- the lightweight path -----------------------------------------------------------------------


@dataclass(frozen=True)
class SimulatedCandidate:
    """A candidate as the policy and the evaluation see it."""

    estimator: str
    ok: bool
    e_R_hat: float | None = None
    e_t_hat: float | None = None
    e_R: float | None = None
    e_t: float | None = None
    seconds: float = 0.0


@dataclass(frozen=True)
class Simulation:
    """The policy's run over a route: decisions in order, the chosen index, what ran."""

    route: list[str]
    decisions: list[str]
    chosen: int
    executed: list[SimulatedCandidate]

    @property
    def answer(self) -> SimulatedCandidate:
        return self.executed[self.chosen]

    @property
    def estimator(self) -> str:
        return self.answer.estimator

    @property
    def e_max(self) -> float:
        """True error of the answer (180 for a failure or when unknown)."""
        a = self.answer
        if not a.ok or a.e_R is None or a.e_t is None:
            return FAILURE_ERROR_DEG
        return max(a.e_R, a.e_t)


def simulate_policy(
    route: Sequence[str],
    lookup: Callable[[str], SimulatedCandidate],
    policy: FallbackConfig,
    *,
    verifier: bool = True,
) -> Simulation:
    """Run the fallback loop over ``route`` as :class:`~agents.orchestrator.PoseAgentPlanner` does.

    ``lookup(estimator)`` gives each candidate when the route reaches it (so estimators the
    policy never reaches are never looked up). ``verifier=False`` is the planner's no-verifier
    mode: the first working candidate is accepted.
    """
    executed: list[SimulatedCandidate] = []
    decisions: list[str] = []
    for index, estimator in enumerate(route):
        executed.append(lookup(estimator))
        remaining = len(route) - index - 1
        if verifier:
            verified = [
                VerifiedCandidate(
                    estimator=c.estimator, ok=c.ok, e_R_hat=c.e_R_hat, e_t_hat=c.e_t_hat
                )
                for c in executed
            ]
            decision = decide(verified, policy, remaining)
            kind, chosen = decision.kind, decision.chosen
        else:
            step = len(executed)
            if executed[-1].ok:
                kind, chosen = "accept", step - 1
            elif step < policy.K and remaining > 0:
                kind, chosen = "continue", None
            else:
                kind, chosen = "fallback", 0
        decisions.append(kind)
        if kind != "continue":
            assert chosen is not None
            return Simulation(list(route), decisions, chosen, executed)
    raise ValueError("the route is empty")  # decide() ends the loop at the last estimator


def simulate_trace(summary: RunSummary, policy: FallbackConfig | None = None) -> Simulation:
    """The lightweight replay of one trace: its recorded route and candidates, ``policy``
    (default: the recorded one). Estimators the recording never reached fail the lookup."""
    recorded = {c.estimator: c for c in summary.candidates}

    def lookup(estimator: str) -> SimulatedCandidate:
        c = recorded.get(estimator)
        if c is None:
            raise KeyError(f"{estimator} was not run in {summary.path}; replay with tables")
        return SimulatedCandidate(
            c.estimator, c.ok, c.e_R_hat, c.e_t_hat, c.e_R, c.e_t, c.duration_s or 0.0
        )

    config = policy or FallbackConfig(**summary.policy_config)
    verifier = bool(summary.planner_config.get("verify_tool"))
    return simulate_policy(summary.route, lookup, config, verifier=verifier)


# ---- policy sweeps over the tables -------------------------------------------------------------


@dataclass
class SweepResult:
    """One policy configuration over every pair of the tables.

    ``pairs``: per pair ``{pair_id, route, decisions, estimator, executed, e_max, seconds}``;
    ``summary``: AUC@5/10/20, mAA@10, median error, mean estimators executed, fallback rate and
    mean estimator seconds per pair.
    """

    config: FallbackConfig
    pairs: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, float] = field(default_factory=dict)


def _table_lookup(tables: TableExecutor, pair_id: str) -> Callable[[str], SimulatedCandidate]:
    def lookup(estimator: str) -> SimulatedCandidate:
        row = tables.candidates.get((pair_id, estimator))
        if row is None:
            return SimulatedCandidate(estimator, ok=False)
        ok = row.get("status") == "ok" and row.get("R") is not None
        predicted = tables.predictions.get((pair_id, estimator)) if ok else None
        # A failed candidate scores the failure error, as a verifier would report it.
        e_hat = predicted or ((None, None) if ok else (FAILURE_ERROR_DEG, FAILURE_ERROR_DEG))
        return SimulatedCandidate(
            estimator,
            ok,
            e_hat[0],
            e_hat[1],
            row.get("e_R"),
            row.get("e_t"),
            float(row.get("total_s") or 0.0),
        )

    return lookup


def sweep_policy(
    tables: TableExecutor,
    planner: RoutePlanner | str,
    configs: Sequence[FallbackConfig],
    *,
    pair_ids: Sequence[str] | None = None,
    candidates: Sequence[str] | None = None,
) -> list[SweepResult]:
    """Evaluate fallback configurations over the cached tables, no estimator re-run.

    Per pair, the route is planned once from the profile table's features (``planner``: a route
    planner or a :mod:`policies.registry` name) over ``candidates`` (default: the estimators the
    candidate table holds for the pair); then each configuration runs the fallback policy on the
    tabled candidates and the verifier predictions of ``tables``. Without predictions the
    planner's no-verifier rule applies (first working candidate). Errors come from the table's
    ground truth (180° for failures and pairs without it).
    """
    if isinstance(planner, str):
        from policies.registry import create_planner

        planner = create_planner(planner)
    verifier = bool(tables.predictions)
    results = [SweepResult(config=config) for config in configs]
    for pair_id in pair_ids or tables.pair_ids:
        names = list(candidates or tables.estimators_by_pair.get(pair_id, []))
        context = RouteContext(pair_id=pair_id, features=tables.features(pair_id), candidates=names)
        route = planner.plan(context).route
        lookup = _table_lookup(tables, pair_id)
        for result in results:
            run = simulate_policy(route, lookup, result.config, verifier=verifier)
            result.pairs.append(
                {
                    "pair_id": pair_id,
                    "route": route,
                    "decisions": run.decisions,
                    "estimator": run.estimator,
                    "executed": [c.estimator for c in run.executed],
                    "e_max": run.e_max,
                    "seconds": sum(c.seconds for c in run.executed),
                }
            )
    for result in results:
        if not result.pairs:
            continue
        errors = [p["e_max"] for p in result.pairs]
        n = len(result.pairs)
        result.summary = {
            **summarize_errors(errors),
            "mean_executed": sum(len(p["executed"]) for p in result.pairs) / n,
            "fallback_rate": sum(p["decisions"][-1] == "fallback" for p in result.pairs) / n,
            "mean_seconds": sum(p["seconds"] for p in result.pairs) / n,
        }
    return results
