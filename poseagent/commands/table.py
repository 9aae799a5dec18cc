"""``poseagent table build|show``: the cached candidate table of a data set."""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from poseagent.errors import CommandError
from poseagent.tables.builder import EXECUTORS, build_table, read_table
from poseagent.tables.candidates import CandidateJob, row_error
from tools.core.argtypes import positive_float, positive_int
from tools.core.dataset import DatasetFormatError, load_dataset
from tools.core.metrics import summarize_errors


def _estimator_names(text: str | None) -> list[str]:
    from tools.estimators.registry import DEFAULT_ESTIMATORS, create_estimator

    if not text:
        return list(DEFAULT_ESTIMATORS)
    names = [name.strip() for name in text.split(",") if name.strip()]
    for name in names:
        try:
            create_estimator(name)
        except ValueError as e:
            raise CommandError(str(e)) from e
    return names


def build(args: argparse.Namespace) -> int:
    try:
        dataset = load_dataset(args.data)
    except DatasetFormatError as e:
        raise CommandError(str(e)) from e
    job = CandidateJob(dataset.name, _estimator_names(args.estimators), args.time_limit)
    report = build_table(
        job,
        dataset.pairs,
        args.out,
        workers=args.workers,
        executor=args.executor,
        progress=not args.quiet,
        limit=args.limit,
        shuffle_seed=args.shuffle_seed,
    )
    print(
        f"{report.table_path}: {report.pairs_run} of {report.pairs_total} pairs run, "
        f"{report.rows_written} rows written in {report.seconds:.1f} s"
    )
    return 0


def show(args: argparse.Namespace) -> int:
    path = Path(args.table)
    if not path.is_file():
        raise CommandError(f"no table at {path}")
    rows = read_table(path)
    by_estimator: dict[str, list[float]] = defaultdict(list)
    failures: dict[str, int] = defaultdict(int)
    for row in rows:
        by_estimator[row["estimator"]].append(row_error(row))
        failures[row["estimator"]] += row["status"] != "ok"
    print(
        f"{'estimator':26s} {'pairs':>6s} {'AUC@5':>6s} {'AUC@10':>6s} {'AUC@20':>6s} {'fail':>5s}"
    )
    for name, errors in by_estimator.items():
        s = summarize_errors(errors)
        print(
            f"{name:26s} {len(errors):6d} {s['auc@5']:6.3f} {s['auc@10']:6.3f} "
            f"{s['auc@20']:6.3f} {failures[name] / len(errors):5.2f}"
        )
    return 0


def report(args: argparse.Namespace) -> int:
    from poseagent.tables.report import load_set_rows, render_markdown, set_figures

    sets = load_set_rows(args.tables)
    if not sets:
        raise CommandError(f"no */candidates.parquet under {args.tables}")
    estimators = _estimator_names(args.estimators)
    figures = []
    for name, rows in sets.items():
        total = len({row["pair_id"] for row in rows})
        if args.data is not None and (args.data / name / "pairs.jsonl").is_file():
            total = len(load_dataset(args.data / name, check_files=False))
        try:
            figures.append(set_figures(name, rows, estimators, total))
        except ValueError as e:
            print(f"skipping {e}")
    print(render_markdown(figures))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("table", help="build or inspect cached candidate tables")
    commands = parser.add_subparsers(dest="table_command", required=True, metavar="ACTION")
    build_parser = commands.add_parser(
        "build", help="run every estimator on every pair (resumable)"
    )
    build_parser.add_argument("data", type=Path, help="a pairs.jsonl data-set folder")
    build_parser.add_argument("--out", type=Path, required=True, help="the Parquet table to write")
    build_parser.add_argument(
        "--estimators", help="comma-separated names (default: the default set)"
    )
    build_parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    build_parser.add_argument("--executor", choices=sorted(EXECUTORS), default="local")
    build_parser.add_argument(
        "--time-limit",
        type=positive_float,
        default=120.0,
        help="seconds per estimator per pair before it is recorded as timeout",
    )
    build_parser.add_argument("--limit", type=positive_int, help="run at most this many new pairs")
    build_parser.add_argument(
        "--shuffle-seed",
        type=int,
        help="run pairs in this seeded random order (an early stop leaves a uniform sample)",
    )
    build_parser.add_argument("--quiet", action="store_true", help="no progress bar")
    build_parser.set_defaults(func=build)
    show_parser = commands.add_parser("show", help="per-estimator accuracy of a table")
    show_parser.add_argument("table", type=Path)
    show_parser.set_defaults(func=show)
    report_parser = commands.add_parser(
        "report", help="per-estimator AUC, failures, speed, wins and the oracle, per set"
    )
    report_parser.add_argument(
        "--tables",
        type=Path,
        default=Path("data/tables"),
        help="folder of <set>/candidates.parquet (default: data/tables)",
    )
    report_parser.add_argument(
        "--data",
        type=Path,
        help="folder of the data sets, to report coverage (e.g. ../shared/data)",
    )
    report_parser.add_argument(
        "--estimators", help="comma-separated names (default: the default set)"
    )
    report_parser.set_defaults(func=report)
