"""``poseagent trace``: show, audit, replay and view JSONL traces of PoseAgent runs.

- ``show TRACE``: the timeline in the terminal;
- ``audit TRACE|DIR``: schema + invariants, exit 1 on any violation or incomplete trace;
- ``replay TRACE|DIR``: exact replay (exit 1 unless every decision is reproduced), or
  counterfactual with ``--planner`` / ``--K`` / ``--tau-r`` / ``--tau-t``, answering calls the
  recording lacks from ``--candidates`` (and ``--profiles``, ``--predictions``) tables;
- ``view TRACE|DIR -o report.html``: one self-contained HTML page.

``--data DIR`` (a data-set folder) adds true errors; without it the data set is looked for
beside the trace's images.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from agentkit.errors import TraceFormatError
from policies.fallback import FallbackConfig
from policies.registry import create_planner, planner_names
from policies.route import RoutePlanner
from poseagent.commands._common import policy_option_error
from poseagent.errors import CommandError
from poseagent.traces.audit import AuditReport, audit_paths
from poseagent.traces.replay import policy_with, replay_summary, replay_trace
from poseagent.traces.run import RunSummary, find_traces, load_summary
from poseagent.traces.show import render_timeline
from poseagent.traces.tables import TableExecutor, load_predictions
from poseagent.traces.truth import GroundTruth
from poseagent.traces.view import write_page
from tools.core.argtypes import positive_int


def _traces(paths: list[Path]) -> list[Path]:
    try:
        found = [trace for path in paths for trace in find_traces(path)]
    except FileNotFoundError as e:
        raise CommandError(str(e)) from e
    if not found:
        raise CommandError(f"no trace files under {', '.join(map(str, paths))}")
    return found


def _truth(args: argparse.Namespace) -> GroundTruth:
    return GroundTruth(list(args.data or []))


def _summaries(paths: list[Path], truth: GroundTruth) -> list[RunSummary]:
    summaries = []
    for path in _traces(paths):
        try:
            summary = load_summary(path)
        except TraceFormatError as e:
            raise CommandError(e.message) from e
        truth.annotate(summary)
        summaries.append(summary)
    return summaries


# ---- show / audit / view -------------------------------------------------------------------------


def show(args: argparse.Namespace) -> int:
    for summary in _summaries(args.traces, _truth(args)):
        sys.stdout.write(render_timeline(summary))
    return 0


def audit(args: argparse.Namespace) -> int:
    try:
        reports = audit_paths(args.traces)
    except FileNotFoundError as e:
        raise CommandError(str(e)) from e
    if not reports:
        raise CommandError("no trace files found")
    failing = [r for r in reports if not (r.ok or (args.allow_incomplete and _only_cut(r)))]
    if args.json:
        payload = {
            "traces": len(reports),
            "ok": sum(r.ok for r in reports),
            "incomplete": sum(r.status == "incomplete" for r in reports),
            "violations": sum(r.status == "violations" for r in reports),
            "corrupt": sum(r.status == "corrupt" for r in reports),
            "reports": [r.model_dump(mode="json") for r in reports],
        }
        print(json.dumps(payload, indent=2))
    else:
        for report in reports:
            print(f"{report.status:<11} {report.path}")
            for v in report.violations:
                where = f" (seq {v.seq})" if v.seq is not None else ""
                print(f"    [{v.check}]{where} {v.message}")
        print(f"{len(reports) - len(failing)} of {len(reports)} traces pass")
    return 1 if failing else 0


def _only_cut(report: AuditReport) -> bool:
    return report.status == "incomplete"


def view(args: argparse.Namespace) -> int:
    summaries = _summaries(args.traces, _truth(args))
    title = args.title or (
        f"PoseAgent trace {summaries[0].pair_id}" if len(summaries) == 1 else "PoseAgent traces"
    )
    path = write_page(summaries, args.out, title=title, data_dirs=list(args.data or []))
    print(f"wrote {path} ({len(summaries)} trace{'s' if len(summaries) != 1 else ''})")
    return 0


# ---- replay ----------------------------------------------------------------------------------


def _route_planner(args: argparse.Namespace) -> RoutePlanner | None:
    if args.planner is None:
        return None
    options: dict[str, Any] = {}
    if args.order:
        if args.planner != "fixed":
            raise CommandError("--order only applies to --planner fixed")
        options["order"] = args.order.split(",")
    if args.planner == "oracle":
        if args.candidates is None:
            raise CommandError("--planner oracle needs --candidates (a table with ground truth)")
        options["tables"] = [args.candidates]
    try:
        return create_planner(args.planner, **options)
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(str(e)) from e


def _tables(args: argparse.Namespace) -> TableExecutor | None:
    if args.candidates is None:
        if args.profiles or args.predictions:
            raise CommandError("--profiles and --predictions need --candidates")
        return None
    predictions = load_predictions(args.predictions) if args.predictions else None
    verifier = None
    if args.verifier:
        from tools.verifiers.registry import create_verifier

        verifier = create_verifier(args.verifier)
    return TableExecutor(args.candidates, args.profiles, predictions, verifier=verifier)


def replay_command(args: argparse.Namespace) -> int:
    route_planner = _route_planner(args)
    tables = _tables(args)
    truth = _truth(args)
    replays = []
    for path in _traces(args.traces):
        policy: FallbackConfig | None = None
        if args.K is not None or args.tau_r is not None or args.tau_t is not None:
            try:
                policy = policy_with(
                    load_summary(path), K=args.K, tau_R=args.tau_r, tau_t=args.tau_t
                )
            except ValidationError as e:
                raise policy_option_error(e) from e
        try:
            replays.append(
                replay_trace(
                    path, route_planner=route_planner, policy=policy, tables=tables, truth=truth
                )
            )
        except (ValueError, KeyError, TraceFormatError) as e:
            raise CommandError(f"{path}: {e}") from e
    exact = route_planner is None and args.K is None and args.tau_r is None and args.tau_t is None
    summary = replay_summary(replays)
    if args.json:
        print(json.dumps({"summary": summary, "replays": [r.to_json() for r in replays]}, indent=2))
    else:
        for r in replays:
            before, after = r.recorded, r.replayed
            head = "identical" if r.identical else f"diverges at step {r.first_divergence_step}"
            print(f"{head:<22} {r.pair_id or r.path}")
            if not r.identical:
                print(
                    f"    decisions {before.decisions} -> {after.decisions}; answer "
                    f"{before.estimator} -> {after.estimator}; ran {before.executed} -> "
                    f"{after.executed}"
                )
                if before.e_max is not None and after.e_max is not None:
                    print(f"    true error {before.e_max:.2f}° -> {after.e_max:.2f}°")
                for call in r.report.unrecorded_calls:
                    source = "tables" if tables is not None else "unanswered"
                    print(f"    not in the trace ({source}): {call['name']}")
        print(json.dumps(summary, indent=2))
    if exact:
        return 0 if all(r.identical for r in replays) else 1
    return 0


# ---- parser ----------------------------------------------------------------------------------


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("trace", help="show, audit, replay or view run traces")
    commands = parser.add_subparsers(dest="trace_command", required=True, metavar="ACTION")

    def common(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("traces", nargs="+", type=Path, help="trace files or folders of them")
        sub.add_argument(
            "--data",
            type=Path,
            action="append",
            help="data-set folder with the pairs' ground truth (true errors); repeatable",
        )

    p = commands.add_parser("show", help="the timeline of a trace in the terminal")
    common(p)
    p.set_defaults(func=show)

    p = commands.add_parser("audit", help="check traces against the schema and invariants")
    p.add_argument("traces", nargs="+", type=Path, help="trace files or folders of them")
    p.add_argument("--json", action="store_true", help="a JSON report on stdout")
    p.add_argument(
        "--allow-incomplete", action="store_true", help="cut-off traces do not fail the audit"
    )
    p.set_defaults(func=audit)

    p = commands.add_parser("replay", help="exact or counterfactual replay")
    common(p)
    p.add_argument("--planner", choices=planner_names(), help="another route planner")
    p.add_argument("--order", help="comma-separated order for --planner fixed")
    p.add_argument("--K", type=positive_int, help="another estimator budget")
    p.add_argument("--tau-r", type=float, help="another rotation threshold (degrees)")
    p.add_argument("--tau-t", type=float, help="another translation threshold (degrees)")
    p.add_argument("--candidates", type=Path, help="candidate table for calls not in the trace")
    p.add_argument("--profiles", type=Path, help="profile table for profile_pair calls")
    p.add_argument(
        "--predictions",
        type=Path,
        help="verifier predictions (csv/parquet/jsonl); `verify eval` predictions were made "
        "with all the pair's candidates known, so for the geometric verifier prefer "
        "--verifier geometric, which sees only the candidates run before, as in the agent",
    )
    p.add_argument(
        "--verifier", help="run this verifier for tabled candidates without a stored prediction"
    )
    p.add_argument("--json", action="store_true", help="a JSON report on stdout")
    p.set_defaults(func=replay_command)

    p = commands.add_parser("view", help="one self-contained HTML page")
    common(p)
    p.add_argument("-o", "--out", type=Path, required=True, help="the HTML file to write")
    p.add_argument("--title", help="page title")
    p.set_defaults(func=view)
