"""Trace tooling for PoseAgent runs: show, audit, replay (exact, counterfactual, table-backed),
policy sweeps and the HTML viewer. The command line is ``poseagent trace``."""

from poseagent.traces.audit import AuditReport, Violation, audit_paths, audit_trace
from poseagent.traces.replay import (
    SweepResult,
    TraceReplay,
    planner_from_trace,
    replay_summary,
    replay_trace,
    simulate_policy,
    simulate_trace,
    sweep_policy,
)
from poseagent.traces.run import RunSummary, find_traces, load_summary, summarize_run
from poseagent.traces.tables import TableExecutor, load_predictions
from poseagent.traces.truth import GroundTruth

__all__ = [
    "AuditReport",
    "GroundTruth",
    "RunSummary",
    "SweepResult",
    "TableExecutor",
    "TraceReplay",
    "Violation",
    "audit_paths",
    "audit_trace",
    "find_traces",
    "load_predictions",
    "load_summary",
    "planner_from_trace",
    "replay_summary",
    "replay_trace",
    "simulate_policy",
    "simulate_trace",
    "summarize_run",
    "sweep_policy",
]
