"""``poseagent trace show``: one trace as a readable timeline in the terminal.

Route with its scores, each tool call with its duration, each candidate with its predicted errors
(and true errors when the pair's ground truth is known), each decision with its reason, the final
answer and the latency breakdown. Plain text, no colour codes, so it pipes and diffs cleanly.
"""

from __future__ import annotations

from agentkit.trace import DecisionEvent, ErrorEvent, RunEnd, ToolCallEvent, ToolResultEvent
from poseagent.traces.run import ESTIMATE_PREFIX, VERIFY_PREFIX, CandidateRecord, RunSummary


def _deg(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}°"


def _seconds(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f} s"


def candidate_line(c: CandidateRecord) -> str:
    """``sift: ok, 525 inliers; predicted (0.31°, 0.42°); true (0.11°, 3.52°)``."""
    parts = [f"{c.estimator}: {c.status}"]
    if c.signals.get("num_inliers") is not None:
        parts.append(f"{c.signals['num_inliers']} inliers")
    if c.message:
        parts.append(c.message)
    text = ", ".join(parts)
    if c.e_R_hat is not None or c.e_t_hat is not None:
        text += f"; predicted (e_R {_deg(c.e_R_hat)}, e_t {_deg(c.e_t_hat)})"
    if c.e_R is not None:
        text += f"; true (e_R {_deg(c.e_R)}, e_t {_deg(c.e_t)})"
    return text


def render_timeline(summary: RunSummary) -> str:
    """The timeline text of one run (see the module docstring)."""
    lines = [
        f"trace   {summary.path or '(in memory)'}",
        f"run     {summary.run_id}   pair {summary.pair_id or '?'}",
    ]
    config = summary.planner_config
    if config:
        route_planner = (config.get("route_planner") or {}).get("name", "?")
        lines.append(
            f"planner {route_planner}; candidates {', '.join(config.get('candidates', []))}; "
            f"verifier {config.get('verify_tool') or 'none'}; policy {config.get('policy')}"
        )
    lines.append("")
    by_call = {c.call_id: c for c in summary.candidates}
    for event in summary.events:
        stamp = f"{event.t:8.3f}s"
        if isinstance(event, ToolCallEvent):
            lines.append(f"{stamp}  step {event.step}  call   {event.name}")
        elif isinstance(event, ToolResultEvent):
            outcome = (
                "error: " + str((event.error or {}).get("message", "")) if event.is_error else "ok"
            )
            lines.append(
                f"{stamp}  step {event.step}  result {event.name} in {_seconds(event.duration_s)}"
                f" ({outcome})"
            )
            candidate = by_call.get(event.call_id)
            if candidate is not None and event.name.startswith(ESTIMATE_PREFIX):
                lines.append(f"{'':20}candidate {candidate_line(candidate)}")
            if event.name.startswith(VERIFY_PREFIX) and event.output:
                lines.append(
                    f"{'':20}verified  predicted e_R {_deg(event.output.get('e_R_hat'))}, "
                    f"e_t {_deg(event.output.get('e_t_hat'))}"
                )
        elif isinstance(event, DecisionEvent):
            lines.append(f"{stamp}  step {event.step}  {event.source} decision '{event.name}'")
            if event.name == "rank":
                scores = event.payload.get("scores", {})
                route = event.payload.get("route", [])
                ranked = ", ".join(
                    f"{i}. {name} ({scores[name]:.3g})" if name in scores else f"{i}. {name}"
                    for i, name in enumerate(route, start=1)
                )
                lines.append(f"{'':20}route {ranked}")
                if event.payload.get("dropped"):
                    lines.append(f"{'':20}dropped {event.payload['dropped']}")
            else:
                payload = event.payload
                lines.append(
                    f"{'':20}after {payload.get('step')} of K={payload.get('K')} "
                    f"(tau_R={payload.get('tau_R')}, tau_t={payload.get('tau_t')}), "
                    f"chosen={payload.get('chosen')}"
                )
            if event.reason:
                lines.append(f"{'':20}why: {event.reason}")
        elif isinstance(event, ErrorEvent):
            lines.append(f"{stamp}  step {event.step}  ERROR {event.error.get('message', '')}")
        elif isinstance(event, RunEnd):
            lines.append(f"{stamp}  end    status {event.status} after {event.steps} steps")
    lines.append("")
    lines += _answer(summary)
    return "\n".join(lines) + "\n"


def _answer(summary: RunSummary) -> list[str]:
    if not summary.complete:
        return ["INCOMPLETE: the trace ends without run_end (the run was cut off)"]
    final = summary.final
    if final is None:
        return [f"no answer: the run ended with status '{summary.status}'"]
    lines = [
        f"answer  {final.get('status')}: {final.get('estimator')} ({final.get('decision')}) — "
        f"{final.get('reason')}"
    ]
    if summary.final_e_R is not None:
        lines.append(
            f"        true error e_R {_deg(summary.final_e_R)}, e_t {_deg(summary.final_e_t)}"
        )
    if summary.latency:
        parts = ", ".join(f"{name} {seconds:.3f}" for name, seconds in summary.latency.items())
        lines.append(f"latency {parts} (s)")
    return lines
