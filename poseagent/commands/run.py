"""``poseagent run``: the agent on one pair (JSON result + trace) or on a whole data set."""

from __future__ import annotations

import argparse
import re
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from pydantic import ValidationError
from tqdm import tqdm

from agentkit.logging import get_logger
from agents.pose_agent import AgentResult, PoseAgent
from policies.registry import planner_names
from poseagent.commands._common import (
    add_policy_options,
    parse_intrinsics,
    policy_from_args,
    print_json,
)
from poseagent.errors import CommandError
from tools.core.argtypes import positive_float, positive_int
from tools.core.dataset import Dataset, DatasetFormatError, load_dataset
from tools.core.metrics import FAILURE_ERROR_DEG, summarize_errors
from tools.core.pair import ImagePair
from tools.estimators.registry import DEFAULT_ESTIMATORS, estimator_names
from tools.verifiers.registry import VERIFIERS

DEFAULT_OUT = Path("runs/latest")
log = get_logger(__name__)


def _safe_name(pair_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", pair_id)[:120]


def build_agent(args: argparse.Namespace) -> PoseAgent:
    names = args.estimators.split(",") if args.estimators else list(DEFAULT_ESTIMATORS)
    known = estimator_names()
    for name in names:
        if name not in known:
            raise CommandError(f"unknown estimator '{name}' (known: {', '.join(known)})")
    options: dict[str, object] = {}
    if args.planner == "fixed" and args.estimators:
        options["order"] = names
    if args.planner == "oracle":
        if args.data is None:
            raise CommandError("the oracle planner needs --data (pairs with ground truth)")
        options["tables"] = [
            args.oracle_table or Path("data/tables") / args.data.name / "candidates.parquet"
        ]
    policy = policy_from_args(args)
    try:
        return PoseAgent.from_pretrained(
            planner=args.planner,
            verifier=None if args.verifier == "none" else args.verifier,
            estimators=names,
            policy=policy,
            seed=args.seed,
            tool_time_limit_s=args.tool_time_limit,
            planner_options=options,
        )
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(str(e)) from e


def summary_table(results: list[AgentResult]) -> str:
    scored = [r for r in results if r.e_R is not None and r.e_t is not None]
    lines = [
        "| pairs | AUC@5 | AUC@10 | AUC@20 | mAA@10 | failed | estimators run / pair | s / pair |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    failed = sum(r.status != "ok" for r in results)
    executed = sum(len(r.executed) for r in results) / max(1, len(results))
    seconds = sum(r.latency_s.get("total", 0.0) for r in results) / max(1, len(results))
    if scored:
        errors = [
            max(r.e_R or 0.0, r.e_t or 0.0) if r.status == "ok" else FAILURE_ERROR_DEG
            for r in scored
        ]
        s = summarize_errors(errors)
        accuracy = f"{s['auc@5']:.3f} | {s['auc@10']:.3f} | {s['auc@20']:.3f} | {s['maa@10']:.3f}"
    else:
        accuracy = "– | – | – | –"
    lines.append(f"| {len(results)} | {accuracy} | {failed} | {executed:.2f} | {seconds:.2f} |")
    return "\n".join(lines)


def run_pair(args: argparse.Namespace) -> int:
    if args.K0 is None or args.K1 is None:
        raise CommandError("a single pair needs --K0 and --K1")
    try:
        pair = ImagePair(
            pair_id=args.pair_id,
            image0=args.image0.resolve(),
            image1=args.image1.resolve(),
            K0=parse_intrinsics(args.K0, "--K0"),
            K1=parse_intrinsics(args.K1, "--K1"),
        )
    except ValidationError as e:
        raise CommandError(e.errors()[0]["msg"]) from e
    args.out.mkdir(parents=True, exist_ok=True)
    trace = args.out / f"{_safe_name(pair.pair_id)}.trace.jsonl"
    result = build_agent(args).run(pair, trace_path=trace)
    print_json(result.model_dump(mode="json"))
    return 0 if result.status == "ok" else 1


def load_batch(folder: Path) -> Dataset:
    """A data set for a batch run: a bad line or a missing image fails that pair, not the
    batch (files are checked when the pair runs; malformed lines come back as rejected)."""
    try:
        return load_dataset(folder, check_files=False, skip_invalid=True)
    except DatasetFormatError as e:
        raise CommandError(str(e)) from e


RESULTS_FILE = "results.jsonl"
"""One :class:`AgentResult` a line, written and flushed as each pair finishes."""


def add_batch_output_options(parser: argparse.ArgumentParser) -> None:
    """``--resume`` / ``--overwrite``: what to do with the results already in ``--out``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--resume",
        action="store_true",
        help="keep the results already in --out and run only the pairs without one",
    )
    group.add_argument(
        "--overwrite",
        action="store_true",
        help="start over in --out, replacing its results and traces",
    )


def earlier_results(out: Path, *, resume: bool, overwrite: bool) -> dict[str, AgentResult]:
    """The results a batch into ``out`` keeps, by pair id (empty unless ``resume``).

    A folder that already holds results is never overwritten silently: that is hours of
    estimator time, or money for a VLM baseline. A line torn by a killed run is skipped (its
    pair runs again).
    """
    path = out / RESULTS_FILE
    held = path.is_file() and path.stat().st_size > 0
    if held and not (resume or overwrite):
        raise CommandError(
            f"{path} already holds results: pass --resume to continue that run, "
            "--overwrite to start over, or choose another --out"
        )
    if overwrite:
        for stale in [path, out / "summary.md", *sorted((out / "traces").glob("*.jsonl"))]:
            stale.unlink(missing_ok=True)
        return {}
    done: dict[str, AgentResult] = {}
    if resume and held:
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                result = AgentResult.model_validate_json(line)
            except ValidationError:
                continue
            done[result.pair_id] = result
    return done


def run_batch(
    run: Callable[[ImagePair, Path], AgentResult],
    dataset: Dataset,
    pairs: Sequence[ImagePair],
    out: Path,
    quiet: bool = False,
    done: Mapping[str, AgentResult] | None = None,
) -> list[AgentResult]:
    """Run ``run(pair, trace_path)`` on every pair, writing ``out/results.jsonl`` as it goes
    and traces to ``out/traces``; rejected lines and pairs that raise become failed results.
    ``done``: earlier results (see :func:`earlier_results`) whose pairs are not run again."""
    traces = out / "traces"
    traces.mkdir(parents=True, exist_ok=True)
    done = done or {}
    results = [
        AgentResult(
            pair_id=r.pair_id or f"line {r.line}",
            status="failed",
            reason=f"invalid pairs.jsonl record: {r.message}",
        )
        for r in dataset.rejected
    ]
    results += [done[pair.pair_id] for pair in pairs if pair.pair_id in done]
    # Earlier results of pairs outside this selection (a smaller --limit) stay too: resuming
    # never drops a result.
    chosen = {pair.pair_id for pair in pairs} | {r.pair_id for r in results}
    results += [r for pair_id, r in done.items() if pair_id not in chosen]
    todo = [pair for pair in pairs if pair.pair_id not in done]
    # The kept results are rewritten to a new file that replaces the old one in one step, so a
    # kill at any moment leaves either the old results or the new ones, never fewer.
    path = out / RESULTS_FILE
    staged = path.with_name(RESULTS_FILE + ".tmp")
    staged.write_text("".join(r.model_dump_json() + "\n" for r in results), encoding="utf-8")
    staged.replace(path)
    with path.open("a", encoding="utf-8") as handle:
        for pair in tqdm(todo, unit="pair", disable=quiet, dynamic_ncols=True):
            trace = traces / f"{_safe_name(pair.pair_id)}.jsonl"
            try:
                result = run(pair, trace)
            except Exception as e:  # one pair's fault must not end the batch
                log.exception("pair_crashed", pair_id=pair.pair_id)
                result = AgentResult.failure(
                    pair, f"internal error: {type(e).__name__}: {e}", trace_path=str(trace)
                )
            results.append(result)
            handle.write(result.model_dump_json() + "\n")
            handle.flush()
    return results


def write_summary(out: Path, header: Sequence[str], results: list[AgentResult]) -> None:
    """``out/summary.md`` (also printed): the header lines, the result table, failed pairs."""
    report = [*header, "", summary_table(results), ""]
    failures = [r for r in results if r.status != "ok"]
    if failures:
        report += ["Failed pairs:", ""] + [f"- `{r.pair_id}`: {r.reason}" for r in failures]
    (out / "summary.md").write_text("\n".join(report) + "\n", encoding="utf-8")
    print("\n".join(report))


def run_dataset(args: argparse.Namespace) -> int:
    dataset = load_batch(args.data)
    pairs = dataset.pairs[: args.limit] if args.limit else dataset.pairs
    done = earlier_results(args.out, resume=args.resume, overwrite=args.overwrite)
    agent = build_agent(args)
    start = time.perf_counter()
    results = run_batch(
        lambda pair, trace: agent.run(pair, trace_path=trace),
        dataset,
        pairs,
        args.out,
        args.quiet,
        done,
    )
    header = [
        f"# PoseAgent run on `{dataset.name}`",
        "",
        batch_line(results, done, time.perf_counter() - start, args.out),
    ]
    write_summary(args.out, header, results)
    return 0


def batch_line(
    results: Sequence[AgentResult], done: Mapping[str, AgentResult], seconds: float, out: Path
) -> str:
    """The summary's first line: how many pairs, how many of them an earlier run had done."""
    kept = sum(1 for r in results if r.pair_id in done)
    resumed = f" ({kept} kept from the earlier run, {len(results) - kept} run now)" if kept else ""
    return f"{len(results)} pairs{resumed} in {seconds:.1f} s; traces in `{out / 'traces'}`."


def dispatch(args: argparse.Namespace) -> int:
    if args.data is not None:
        if args.image0 or args.image1:
            raise CommandError("give either IMAGE0 IMAGE1 or --data, not both")
        return run_dataset(args)
    if not (args.image0 and args.image1):
        raise CommandError("give IMAGE0 IMAGE1 (with --K0/--K1) or --data DIR")
    return run_pair(args)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run the agent on one pair or a data set")
    parser.add_argument("image0", nargs="?", type=Path)
    parser.add_argument("image1", nargs="?", type=Path)
    parser.add_argument("--K0", help="intrinsics of image 0: fx,fy,cx,cy or 9 values")
    parser.add_argument("--K1", help="intrinsics of image 1: fx,fy,cx,cy or 9 values")
    parser.add_argument("--pair-id", default="pair", help="id of a single pair (names its trace)")
    parser.add_argument("--data", type=Path, help="a pairs.jsonl data-set folder")
    parser.add_argument("--limit", type=positive_int, help="only the first N pairs of --data")
    parser.add_argument(
        "--estimators",
        help=f"comma-separated candidate estimators (default: {','.join(DEFAULT_ESTIMATORS)})",
    )
    parser.add_argument(
        "--planner",
        choices=planner_names(),
        default="learned",
        help="route planner (default: learned, the shipped ranker)",
    )
    parser.add_argument(
        "--verifier",
        choices=[*VERIFIERS, "none"],
        default="geometric",
        help="verifier behind the fallback policy (default: geometric)",
    )
    add_policy_options(parser)
    parser.add_argument(
        "--oracle-table",
        type=Path,
        help="candidate table with ground-truth errors for --planner oracle",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--tool-time-limit",
        type=positive_float,
        default=120.0,
        help="seconds before a tool call is recorded as timed out",
    )
    add_batch_output_options(parser)
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"folder for traces and results (default: {DEFAULT_OUT})",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=dispatch)
