"""A PoseAgent trace read back as one structured run: route, candidates, decisions, answer.

:func:`summarize_run` turns the flat event list of :mod:`agentkit.trace` into a
:class:`RunSummary`, the one view that ``trace show``, ``trace audit``, ``trace view`` and the
replay reports all read, so they agree on what a trace says. It never raises on a trace cut
short: whatever was recorded is summarised and ``complete`` says whether the run finished.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agentkit.trace import (
    DecisionEvent,
    ErrorEvent,
    RunEnd,
    RunStart,
    ToolCallEvent,
    ToolResultEvent,
    TraceEvent,
    read_trace,
)

ESTIMATE_PREFIX = "estimate_"
VERIFY_PREFIX = "verify_"
PROFILE_TOOL = "profile_pair"


@dataclass
class CandidateRecord:
    """One executed estimator as the trace recorded it (plus its verification, if any).

    ``pose`` is the ``cam1_from_cam0`` dict of an ok candidate; ``e_R``/``e_t`` are the true
    errors (degrees), filled only when the pair's ground truth is known (see
    :mod:`poseagent.traces.truth`).
    """

    estimator: str
    step: int
    call_id: str
    status: str
    pose: dict[str, Any] | None
    duration_s: float | None
    message: str = ""
    signals: dict[str, Any] = field(default_factory=dict)
    e_R_hat: float | None = None
    e_t_hat: float | None = None
    verify_status: str | None = None
    verify_duration_s: float | None = None
    e_R: float | None = None
    e_t: float | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.pose is not None

    @property
    def e_max(self) -> float | None:
        if self.e_R is None or self.e_t is None:
            return None
        return max(self.e_R, self.e_t)


@dataclass
class PolicyRecord:
    """One recorded policy decision: ``accept`` / ``continue`` / ``fallback`` and its payload."""

    seq: int
    step: int
    name: str
    payload: dict[str, Any]
    reason: str


@dataclass
class RunSummary:
    """Everything a person (or audit) asks of one PoseAgent trace.

    ``status``: the run_end status (``final``, ``limit``, ``error``) or ``incomplete`` for a trace
    without run_end. ``final_e_R``/``final_e_t``: true errors of the answer when ground truth is
    known (180 for a failed answer).
    """

    path: Path | None
    events: list[TraceEvent]
    complete: bool
    truncated_line: int | None
    run_id: str
    pair_id: str
    planner_config: dict[str, Any]
    pair_input: dict[str, Any] | None
    tool_names: list[str]
    profile: dict[str, Any] | None = None
    profile_error: str | None = None
    profile_duration_s: float | None = None
    rank: DecisionEvent | None = None
    candidates: list[CandidateRecord] = field(default_factory=list)
    policy: list[PolicyRecord] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)
    status: str = "incomplete"
    final: dict[str, Any] | None = None
    latency: dict[str, float] = field(default_factory=dict)
    duration_s: float | None = None
    final_e_R: float | None = None
    final_e_t: float | None = None

    @property
    def route(self) -> list[str]:
        return list(self.rank.payload.get("route", [])) if self.rank is not None else []

    @property
    def scores(self) -> dict[str, float]:
        return dict(self.rank.payload.get("scores", {})) if self.rank is not None else {}

    @property
    def last_decision(self) -> str | None:
        """``accept`` / ``fallback`` (or ``continue`` for a cut-off run), None before any."""
        return self.policy[-1].name if self.policy else None

    @property
    def answer_status(self) -> str:
        """``ok`` / ``failed`` from the final answer, else the run status."""
        if self.final is not None:
            return str(self.final.get("status", "failed"))
        return self.status

    @property
    def is_failure(self) -> bool:
        return self.answer_status != "ok"

    @property
    def is_fallback(self) -> bool:
        return self.last_decision == "fallback"

    @property
    def policy_config(self) -> dict[str, Any]:
        return dict(self.planner_config.get("policy") or {})

    @property
    def final_e_max(self) -> float | None:
        if self.final_e_R is None or self.final_e_t is None:
            return None
        return max(self.final_e_R, self.final_e_t)


def load_summary(path: str | Path) -> RunSummary:
    """Read a trace file (tolerating a cut last line) and summarise it."""
    read = read_trace(path)
    return summarize_run(read.events, path=Path(path), truncated_line=read.truncated_line)


def summarize_run(
    events: Sequence[TraceEvent],
    *,
    path: Path | None = None,
    truncated_line: int | None = None,
) -> RunSummary:
    """Fold the events of one PoseAgent run into a :class:`RunSummary`."""
    start = events[0] if events and isinstance(events[0], RunStart) else None
    calls = {e.call_id: e for e in events if isinstance(e, ToolCallEvent)}
    summary = RunSummary(
        path=path,
        events=list(events),
        complete=bool(events) and isinstance(events[-1], RunEnd),
        truncated_line=truncated_line,
        run_id=start.run_id if start else "",
        pair_id=str(start.config.get("pair_id", "")) if start else "",
        planner_config=dict(start.planner_config) if start else {},
        pair_input=_pair_input(calls.values()),
        tool_names=list(start.tools) if start else [],
    )
    for event in events:
        if isinstance(event, ToolResultEvent):
            _add_result(summary, event)
        elif isinstance(event, DecisionEvent):
            if event.source == "planner" and event.name == "rank":
                summary.rank = event
            elif event.source == "policy":
                summary.policy.append(
                    PolicyRecord(event.seq, event.step, event.name, event.payload, event.reason)
                )
        elif isinstance(event, ErrorEvent):
            summary.errors.append(dict(event.error))
        elif isinstance(event, RunEnd):
            summary.status = event.status
            summary.final = event.final
            summary.latency = dict(event.latency)
            summary.duration_s = event.duration_s
    return summary


def _pair_input(calls: Any) -> dict[str, Any] | None:
    # Every PoseAgent tool gets the pair's input (verify_* adds the candidate on top).
    for call in calls:
        if call.name == PROFILE_TOOL or call.name.startswith(ESTIMATE_PREFIX):
            return {k: v for k, v in call.input.items() if k in ("image0", "image1", "K0", "K1")}
    return None


def _error_message(event: ToolResultEvent) -> str:
    return str((event.error or {}).get("message", "")) if event.is_error else ""


def _add_result(summary: RunSummary, event: ToolResultEvent) -> None:
    if event.name == PROFILE_TOOL:
        summary.profile = event.output
        summary.profile_error = _error_message(event) or None
        summary.profile_duration_s = event.duration_s
    elif event.name.startswith(ESTIMATE_PREFIX):
        candidate = (event.output or {}).get("candidate") or {}
        pose = candidate.get("cam1_from_cam0") if candidate.get("status") == "ok" else None
        summary.candidates.append(
            CandidateRecord(
                estimator=event.name.removeprefix(ESTIMATE_PREFIX),
                step=event.step,
                call_id=event.call_id,
                status=str(candidate.get("status", "error")) if not event.is_error else "error",
                pose=pose,
                duration_s=event.duration_s,
                message=_error_message(event) or str(candidate.get("message", "")),
                signals={
                    k: candidate.get(k)
                    for k in ("num_matches", "num_inliers", "inlier_ratio")
                    if k in candidate
                },
            )
        )
    elif event.name.startswith(VERIFY_PREFIX) and summary.candidates:
        # The planner verifies the latest candidate right after estimating it.
        latest = summary.candidates[-1]
        output = event.output or {}
        latest.e_R_hat = output.get("e_R_hat")
        latest.e_t_hat = output.get("e_t_hat")
        latest.verify_status = str(output.get("status", "error")) if not event.is_error else "error"
        latest.verify_duration_s = event.duration_s


def find_traces(path: str | Path) -> list[Path]:
    """A trace file itself, or every ``*.jsonl`` under a folder (sorted, recursively)."""
    target = Path(path)
    if target.is_dir():
        # A run folder also holds results.jsonl: keep only files that start like a trace.
        return sorted(p for p in target.rglob("*.jsonl") if p.is_file() and _looks_like_trace(p))
    if not target.exists():
        raise FileNotFoundError(f"no trace file or folder at {target}")
    return [target]


def _looks_like_trace(path: Path) -> bool:
    with path.open("rb") as handle:
        head = handle.read(200)
    return b'"run_start"' in head or not head.strip()
