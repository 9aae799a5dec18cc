"""Audit a PoseAgent trace: the event schema plus the invariants a correct run must satisfy.

Checks (each violation names its check, the event ``seq`` and what is wrong):

- ``schema``: every line validates against ``traces/trace_event.schema.json`` (jsonschema), and
  ``seq`` counts 0, 1, 2, ... in file order;
- ``calls``: every tool call is answered by exactly one result of the same tool, after it;
- ``budget``: the number of ``estimate_*`` calls is at most the policy's budget ``K``;
- ``policy``: each policy decision is recomputed with :func:`policies.fallback.decide` from the
  predicted errors the verifier recorded and the recorded thresholds, and must match (kind and
  chosen candidate); the decision's own copy of the candidates must match the tool outputs;
- ``final``: the final answer's pose and estimator are those of the chosen candidate;
- ``durations``: durations are non-negative, event times never go back, tool durations sum to at
  most the run's total and the latency breakdown adds up.

A trace without ``run_end`` (the process was killed) is ``incomplete``, not corrupt: its prefix is
still audited, and the call in flight when it was cut is not counted as unanswered. A line that is
not JSON in the middle of a file is ``corrupt``.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import jsonschema
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from agentkit.errors import TraceFormatError
from agentkit.trace import (
    RunEnd,
    ToolCallEvent,
    ToolResultEvent,
    read_trace,
)
from policies.fallback import FallbackConfig, PolicyDecision, VerifiedCandidate, decide
from poseagent.traces.run import ESTIMATE_PREFIX, RunSummary, find_traces, summarize_run

AuditStatus = Literal["ok", "incomplete", "violations", "corrupt"]
CHECKS = ("schema", "calls", "budget", "policy", "final", "durations")

# Floating-point slack for sums of durations recorded separately (each rounded by JSON).
_TIME_EPS = 1e-6


class Violation(BaseModel):
    """One broken invariant: which check, at which event (``seq``, None for the whole run)."""

    model_config = ConfigDict(frozen=True)

    check: str
    message: str
    seq: int | None = None


class AuditReport(BaseModel):
    """The audit of one trace file. ``ok`` only for a complete trace without violations."""

    model_config = ConfigDict(frozen=True)

    path: str
    status: AuditStatus
    run_id: str = ""
    pair_id: str = ""
    events: int = 0
    checks: list[str] = Field(default_factory=list)
    violations: list[Violation] = Field(default_factory=list)
    truncated_line: int | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@lru_cache(maxsize=1)
def _validator() -> Any:
    import traces  # the committed schema ships with the ``traces`` package

    schema_path = Path(getattr(traces, "SCHEMA_PATH", ""))
    schema = json.loads(schema_path.read_text(encoding="utf-8"))
    return jsonschema.Draft202012Validator(schema)


def audit_trace(path: str | Path) -> AuditReport:
    """Audit one trace file (see the module docstring for the checks)."""
    path = Path(path)
    try:
        read = read_trace(path)
    except TraceFormatError as e:
        return AuditReport(
            path=str(path),
            status="corrupt",
            violations=[Violation(check="schema", message=e.message)],
        )
    violations = _schema_violations(path, read.truncated_line)
    summary = summarize_run(read.events, path=path, truncated_line=read.truncated_line)
    violations += audit_summary(summary)
    if violations:
        status: AuditStatus = "violations"
    elif not summary.complete:
        status = "incomplete"
    else:
        status = "ok"
    return AuditReport(
        path=str(path),
        status=status,
        run_id=summary.run_id,
        pair_id=summary.pair_id,
        events=len(read.events),
        checks=list(CHECKS),
        violations=violations,
        truncated_line=read.truncated_line,
    )


def audit_paths(paths: Sequence[str | Path]) -> list[AuditReport]:
    """Audit every trace file given or found (recursively) under the given folders."""
    return [audit_trace(trace) for path in paths for trace in find_traces(path)]


def _schema_violations(path: Path, truncated_line: int | None) -> list[Violation]:
    # Validated against the committed JSON Schema, independently of the pydantic models that
    # wrote the file: a schema that drifted from the writer shows up here.
    validator = _validator()
    violations = []
    lines = path.read_bytes().split(b"\n")
    for number, line in enumerate(lines, start=1):
        if not line.strip() or number == truncated_line:
            continue
        record = json.loads(line)
        for error in validator.iter_errors(record):
            where = "/".join(str(p) for p in error.absolute_path) or "(event)"
            violations.append(
                Violation(
                    check="schema",
                    message=f"line {number}: {where}: {error.message}",
                    seq=record.get("seq") if isinstance(record, dict) else None,
                )
            )
    return violations


def audit_summary(summary: RunSummary) -> list[Violation]:
    """The invariant checks on already parsed events (the schema is the file's business)."""
    return [
        *_check_sequence(summary),
        *_check_calls(summary),
        *_check_budget(summary),
        *_check_policy(summary),
        *_check_final(summary),
        *_check_durations(summary),
    ]


def _check_sequence(summary: RunSummary) -> list[Violation]:
    return [
        Violation(check="schema", message=f"event {i} has seq {e.seq}", seq=e.seq)
        for i, e in enumerate(summary.events)
        if e.seq != i
    ]


def _check_calls(summary: RunSummary) -> list[Violation]:
    violations = []
    calls: dict[str, ToolCallEvent] = {}
    answers: Counter[str] = Counter()
    for event in summary.events:
        if isinstance(event, ToolCallEvent):
            if event.call_id in calls:
                violations.append(
                    Violation(
                        check="calls", message=f"call id {event.call_id} reused", seq=event.seq
                    )
                )
            calls[event.call_id] = event
        elif isinstance(event, ToolResultEvent):
            call = calls.get(event.call_id)
            answers[event.call_id] += 1
            if call is None:
                violations.append(
                    Violation(
                        check="calls",
                        message=f"result for call {event.call_id} that was never made (or "
                        "before it was made)",
                        seq=event.seq,
                    )
                )
            elif call.name != event.name:
                violations.append(
                    Violation(
                        check="calls",
                        message=f"call {event.call_id} was to '{call.name}' but its result is "
                        f"from '{event.name}'",
                        seq=event.seq,
                    )
                )
            if event.is_error != (event.error is not None) or (
                event.output is not None and event.error is not None
            ):
                violations.append(
                    Violation(
                        check="calls",
                        message=f"result of {event.call_id} must hold output XOR error",
                        seq=event.seq,
                    )
                )
    last_step = max((e.step for e in calls.values()), default=0)
    for call_id, call in calls.items():
        count = answers[call_id]
        # A cut-off run may stop between a call and its result: only that step is excused.
        if count == 0 and not summary.complete and call.step == last_step:
            continue
        if count != 1:
            violations.append(
                Violation(
                    check="calls",
                    message=f"call {call_id} ({call.name}) answered {count} times, expected once",
                    seq=call.seq,
                )
            )
    return violations


def _budget(summary: RunSummary) -> int | None:
    K = summary.policy_config.get("K")
    if K is None and summary.policy:
        K = summary.policy[0].payload.get("K")
    return int(K) if isinstance(K, int | float) else None


def _check_budget(summary: RunSummary) -> list[Violation]:
    estimates = [
        e
        for e in summary.events
        if isinstance(e, ToolCallEvent) and e.name.startswith(ESTIMATE_PREFIX)
    ]
    K = _budget(summary)
    if K is None:
        if estimates:
            return [Violation(check="budget", message="estimators ran but no budget K recorded")]
        return []
    if len(estimates) > K:
        return [
            Violation(
                check="budget",
                message=f"{len(estimates)} estimate calls exceed the budget K={K}",
                seq=estimates[K].seq,
            )
        ]
    return []


def _first_working(
    candidates: Sequence[VerifiedCandidate], K: int, remaining: int
) -> tuple[str, int | None]:
    """The orchestrator's no-verifier rule (first working candidate), as (kind, chosen)."""
    step = len(candidates)
    if candidates[-1].ok:
        return "accept", step - 1
    if step < K and remaining > 0:
        return "continue", None
    return "fallback", 0


def _check_policy(summary: RunSummary) -> list[Violation]:
    violations = []
    estimate_seqs = [
        e.seq
        for e in summary.events
        if isinstance(e, ToolResultEvent) and e.name.startswith(ESTIMATE_PREFIX)
    ]
    route = summary.route
    for record in summary.policy:
        payload = record.payload

        def fail(message: str, record_seq: int = record.seq) -> None:
            violations.append(Violation(check="policy", message=message, seq=record_seq))

        n = sum(1 for seq in estimate_seqs if seq < record.seq)
        executed = summary.candidates[:n]
        recorded = [
            VerifiedCandidate(
                estimator=c.estimator, ok=c.ok, e_R_hat=c.e_R_hat, e_t_hat=c.e_t_hat
            ).model_dump()
            for c in executed
        ]
        if payload.get("candidates") != recorded:
            fail(
                f"'{record.name}' at step {record.step}: its candidates "
                f"{payload.get('candidates')} differ from the recorded tool outputs {recorded}"
            )
        try:
            config = FallbackConfig(tau_R=payload["tau_R"], tau_t=payload["tau_t"], K=payload["K"])
        except (KeyError, ValidationError) as e:
            fail(f"'{record.name}' at step {record.step} lacks valid thresholds/budget: {e}")
            continue
        expected_config = summary.policy_config
        if (
            expected_config
            and config.model_dump() != FallbackConfig(**expected_config).model_dump()
        ):
            fail(
                f"'{record.name}' used {config.model_dump()} but the run was configured with "
                f"{expected_config}"
            )
        remaining = len(route) - n
        if payload.get("remaining") != remaining:
            fail(
                f"'{record.name}' records remaining={payload.get('remaining')}, "
                f"expected {remaining}"
            )
        if not executed:
            fail(f"'{record.name}' at step {record.step} decided before any estimator ran")
            continue
        candidates = [VerifiedCandidate.model_validate(c) for c in recorded]
        if payload.get("verifier"):
            decision: PolicyDecision = decide(candidates, config, remaining)
            kind: str = decision.kind
            chosen = decision.chosen
        else:
            kind, chosen = _first_working(candidates, config.K, remaining)
        if (record.name, payload.get("chosen")) != (kind, chosen):
            fail(
                f"recorded '{record.name}' (chosen={payload.get('chosen')}) at step "
                f"{record.step}, but the policy recomputed from the recorded predicted errors "
                f"({[(c.estimator, c.e_R_hat, c.e_t_hat) for c in candidates]}) and "
                f"tau_R={config.tau_R}, tau_t={config.tau_t}, K={config.K} gives '{kind}' "
                f"(chosen={chosen})"
            )
    return violations


def _poses_equal(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    try:
        values_a = [*(x for row in a["R"] for x in row), *a["t"]]
        values_b = [*(x for row in b["R"] for x in row), *b["t"]]
    except (KeyError, TypeError):
        return False
    return len(values_a) == len(values_b) and all(
        math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-12)
        for x, y in zip(values_a, values_b, strict=True)
    )


def _check_final(summary: RunSummary) -> list[Violation]:
    final = summary.final
    end = next((e for e in summary.events if isinstance(e, RunEnd)), None)
    if final is None or end is None:
        return []
    if not summary.policy:
        return [Violation(check="final", message="a final answer without a policy decision")]
    last = summary.policy[-1]
    violations = []
    if last.name not in ("accept", "fallback"):
        violations.append(
            Violation(
                check="final",
                message=f"the run answered after a '{last.name}' decision",
                seq=end.seq,
            )
        )
    chosen = last.payload.get("chosen")
    if not isinstance(chosen, int) or not 0 <= chosen < len(summary.candidates):
        violations.append(
            Violation(check="final", message=f"chosen index {chosen} is not a candidate")
        )
        return violations
    candidate = summary.candidates[chosen]
    if final.get("estimator") != candidate.estimator:
        violations.append(
            Violation(
                check="final",
                message=f"the answer names '{final.get('estimator')}' but the policy chose "
                f"'{candidate.estimator}'",
                seq=end.seq,
            )
        )
    if not _poses_equal(final.get("cam1_from_cam0"), candidate.pose):
        violations.append(
            Violation(
                check="final",
                message=f"the final pose is not the pose of the chosen candidate "
                f"({candidate.estimator}, index {chosen})",
                seq=end.seq,
            )
        )
    if final.get("decision") != last.name:
        violations.append(
            Violation(
                check="final",
                message=f"the answer says decision '{final.get('decision')}', the last policy "
                f"decision was '{last.name}'",
                seq=end.seq,
            )
        )
    if final.get("status") == "ok" and candidate.pose is None:
        violations.append(Violation(check="final", message="status ok without a pose"))
    return violations


def _check_durations(summary: RunSummary) -> list[Violation]:
    violations = []
    previous = -math.inf
    tool_total = 0.0
    per_tool: dict[str, float] = {}
    for event in summary.events:
        if event.t < previous - _TIME_EPS:
            violations.append(
                Violation(
                    check="durations", message=f"time goes back: t={event.t:g}", seq=event.seq
                )
            )
        previous = max(previous, event.t)
        if isinstance(event, ToolResultEvent):
            if event.duration_s < 0 or not math.isfinite(event.duration_s):
                violations.append(
                    Violation(
                        check="durations",
                        message=f"{event.name} has duration {event.duration_s}",
                        seq=event.seq,
                    )
                )
            tool_total += event.duration_s
            per_tool[event.name] = per_tool.get(event.name, 0.0) + event.duration_s
    end = next((e for e in summary.events if isinstance(e, RunEnd)), None)
    if end is None:
        return violations
    if end.duration_s < 0:
        violations.append(
            Violation(check="durations", message="negative run duration", seq=end.seq)
        )
    if tool_total > end.duration_s + _TIME_EPS:
        violations.append(
            Violation(
                check="durations",
                message=f"tool durations sum to {tool_total:.6f} s, more than the run's "
                f"{end.duration_s:.6f} s",
                seq=end.seq,
            )
        )
    for name, seconds in per_tool.items():
        recorded = end.latency.get(name)
        if recorded is None or not math.isclose(recorded, seconds, rel_tol=1e-6, abs_tol=1e-6):
            violations.append(
                Violation(
                    check="durations",
                    message=f"latency[{name}]={recorded} but its calls took {seconds:.6f} s",
                    seq=end.seq,
                )
            )
    return violations
