"""``poseagent rank``: train the learned ranker, evaluate the route planners, route one profile.

- ``rank train --tables data/tables --out poseagent/models/``: the shipped model, trained on every
  usable pair (deterministic), with its metadata;
- ``rank eval --tables data/tables --out DIR``: the scene-disjoint evaluation (report.md,
  results.json, plots) of the learned ranker against fixed order, random and oracle;
- ``rank route PROFILE.json --planner NAME``: the route a registered planner gives one profile
  (the JSON that ``poseagent profile IMAGE0 IMAGE1`` prints, or a bare features object).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from policies.registry import create_planner, planner_names
from poseagent.commands._common import print_json
from poseagent.errors import CommandError
from tools.core.argtypes import positive_int
from tools.estimators.registry import DEFAULT_ESTIMATORS

DEFAULT_TABLES = Path("data/tables")


def _log(quiet: bool) -> Any:
    start = time.perf_counter()

    def log(message: str) -> None:
        if not quiet:
            print(f"[{time.perf_counter() - start:7.1f} s] {message}", file=sys.stderr, flush=True)

    return log


def _load(args: argparse.Namespace) -> tuple[Any, Any]:
    from poseagent.ranking.data import TableError, load_tables

    sets = args.sets.split(",") if args.sets else None
    estimators = args.estimators.split(",") if args.estimators else None
    try:
        return load_tables(args.tables, sets=sets, estimators=estimators)
    except TableError as e:
        raise CommandError(str(e)) from e


def _coverage_lines(coverage: Any) -> list[str]:
    return [
        f"  {c.dataset}: {c.used_pairs} pairs used ({c.complete_pairs} with all "
        f"estimators, {c.profile_pairs} profiled), {len(c.scenes)} scene(s)"
        for c in coverage
    ]


def train(args: argparse.Namespace) -> int:
    from poseagent.ranking.train import RankerConfig, importance_by_group, train_ranker

    data, coverage = _load(args)
    log = _log(args.quiet)
    log(
        f"training on {data.n_pairs} pairs × {len(data.estimators)} estimators:\n"
        + "\n".join(_coverage_lines(coverage))
    )
    config = RankerConfig(feature_group=args.group, seed=args.seed, n_jobs=args.threads)
    ranker = train_ranker(
        data,
        config,
        training={
            "tables": str(args.tables),
            "coverage": {
                c.dataset: {
                    "used": c.used_pairs,
                    "profiled": c.profile_pairs,
                    "complete": c.complete_pairs,
                }
                for c in coverage
            },
        },
    )
    model_path, meta_path = ranker.save(args.out)
    print_json(
        {
            "model": str(model_path),
            "metadata": str(meta_path),
            "pairs": data.n_pairs,
            "estimators": data.estimators,
            "fixed_order": ranker.metadata.fixed_order,
            "importance_by_group": importance_by_group(ranker),
        }
    )
    return 0


def evaluate(args: argparse.Namespace) -> int:
    from poseagent.ranking.evaluate import EvalConfig
    from poseagent.ranking.evaluate import evaluate as run_evaluation
    from poseagent.ranking.report import write_report
    from poseagent.ranking.train import RankerConfig

    groups = tuple(args.groups.split(","))
    data, coverage = _load(args)
    log = _log(args.quiet)
    log("\n".join(["coverage:", *_coverage_lines(coverage)]))
    config = EvalConfig(
        folds=args.folds,
        groups=groups,
        random_seed=args.seed,
        ranker=RankerConfig(seed=args.seed, n_jobs=args.threads),
    )
    try:
        results = run_evaluation(data, coverage, config, log=log)
    except ValueError as e:
        raise CommandError(str(e)) from e
    command = (
        "poseagent " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if len(sys.argv) > 1 else ""
    )
    paths = write_report(results, args.out, command=command)
    print("\n".join(str(p) for p in paths))
    return 0


def _features(path: str) -> tuple[dict[str, float | None], str | None]:
    """Features (and the profile's schema version, if it says) from a profile JSON file."""
    text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    try:
        payload = json.loads(text)
    except json.JSONDecodeError as e:
        raise CommandError(f"{path}: not JSON ({e})") from e
    if not isinstance(payload, dict):
        raise CommandError(f"{path}: expected a JSON object")
    features = payload.get("features", payload)
    version = payload.get("schema_version")
    try:
        return {k: None if v is None else float(v) for k, v in features.items()}, version
    except (TypeError, ValueError, AttributeError) as e:
        raise CommandError(f"{path}: features must be an object of numbers or null ({e})") from e


def route(args: argparse.Namespace) -> int:
    from policies.learned_ranker import FeatureSchemaError
    from policies.oracle import MissingGroundTruthError
    from policies.route import RouteContext
    from tools.profilers.schema import FEATURE_SCHEMA_VERSION

    features, version = _features(args.profile)
    if version is not None and int(version) != FEATURE_SCHEMA_VERSION:
        raise CommandError(
            f"{args.profile}: profile of feature schema v{version}, this code has "
            f"v{FEATURE_SCHEMA_VERSION}: re-profile the pair"
        )
    options: dict[str, Any] = {}
    if args.planner in ("learned", "fixed") and args.model:
        options["model"] = args.model
    if args.planner == "random":
        options["seed"] = args.seed
    if args.planner == "oracle":
        options["tables"] = [str(p) for p in args.candidate_tables or []]
    candidates = args.candidates.split(",") if args.candidates else list(DEFAULT_ESTIMATORS)
    try:
        planner = create_planner(args.planner, **options)
        result = planner.plan(
            RouteContext(pair_id=args.pair_id, features=features, candidates=candidates)
        )
    except (FeatureSchemaError, MissingGroundTruthError, FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from e
    print_json({"planner": planner.name, **result.model_dump(mode="json")})
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "rank",
        help="train / evaluate the ranker; route a profile",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="rank_command", required=True, metavar="ACTION")

    def tables_options(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--tables",
            type=Path,
            default=DEFAULT_TABLES,
            help=f"folder of <set>/{{profiles,candidates}}.parquet (default: {DEFAULT_TABLES})",
        )
        p.add_argument("--sets", help="comma-separated set folders (default: all with both)")
        p.add_argument(
            "--estimators",
            help="comma-separated estimators to rank (default: "
            "those in every set's candidate table)",
        )
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--threads", type=positive_int, default=1, help="XGBoost training threads")
        p.add_argument("--quiet", action="store_true", help="no progress on stderr")

    p_train = commands.add_parser("train", help="train the shipped ranker on all usable pairs")
    tables_options(p_train)
    p_train.add_argument(
        "--group",
        default="all",
        choices=("scene", "geometry", "all"),
        help="profile feature group the model reads",
    )
    p_train.add_argument(
        "--out",
        type=Path,
        default=Path("poseagent/models"),
        help="folder for ranker.json + ranker.meta.json",
    )
    p_train.set_defaults(func=train)

    p_eval = commands.add_parser("eval", help="scene-disjoint evaluation report")
    tables_options(p_eval)
    p_eval.add_argument("--out", type=Path, required=True, help="report folder")
    p_eval.add_argument(
        "--folds", type=positive_int, default=5, help="grouped K-fold over scene keys"
    )
    p_eval.add_argument(
        "--groups", default="scene,geometry,all", help="feature groups of the ablation"
    )
    p_eval.set_defaults(func=evaluate)

    p_route = commands.add_parser("route", help="route one profile with a registered planner")
    p_route.add_argument("profile", help="profile JSON file (or - for stdin)")
    p_route.add_argument("--planner", default="learned", choices=planner_names())
    p_route.add_argument(
        "--candidates", help=f"comma-separated candidates (default: {','.join(DEFAULT_ESTIMATORS)})"
    )
    p_route.add_argument("--pair-id", default="pair")
    p_route.add_argument("--model", type=Path, help="ranker folder or file (default: shipped)")
    p_route.add_argument("--seed", type=int, default=0, help="seed of the random planner")
    p_route.add_argument(
        "--candidate-tables",
        type=Path,
        nargs="*",
        help="candidate tables with ground truth (oracle only)",
    )
    p_route.set_defaults(func=route)
