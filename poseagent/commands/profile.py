"""``poseagent profile``: the feature profile of one pair (JSON), or a profile table of a set.

::

    poseagent profile IMAGE0 IMAGE1 --K0 fx,fy,cx,cy --K1 fx,fy,cx,cy [--groups all]
    poseagent profile --data DATASET_DIR --out profiles.parquet [--limit N] [--workers W]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from poseagent.commands._common import parse_intrinsics, print_json
from poseagent.errors import CommandError
from poseagent.tables.builder import build_table
from tools.core.argtypes import positive_int
from tools.core.dataset import DatasetFormatError, load_dataset
from tools.profilers.images import PROFILE_LONG_SIDE
from tools.profilers.schema import ABLATIONS, GROUPS, feature_names

GROUP_CHOICES = tuple(dict.fromkeys([*ABLATIONS, *GROUPS]))


def _groups(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    try:
        feature_names(names)
    except ValueError as e:
        raise CommandError(str(e)) from e
    return names


def profile_pair(args: argparse.Namespace) -> int:
    from agents.profiling_agent import ProfilingAgent  # deferred: imports torch

    if len(args.images) != 2:
        raise CommandError(f"expected two images (IMAGE0 IMAGE1), got {len(args.images)}")
    if args.K0 is None or args.K1 is None:
        raise CommandError("--K0 and --K1 are required to profile a pair")
    for path in args.images:
        if not Path(path).is_file():
            raise CommandError(f"image file not found: {path}")
    K0, K1 = parse_intrinsics(args.K0, "--K0"), parse_intrinsics(args.K1, "--K1")
    agent = ProfilingAgent(groups=_groups(args.groups), long_side=args.long_side)
    profile = agent.profile(str(args.images[0]), str(args.images[1]), K0, K1)
    if "load" in profile.reasons:
        raise CommandError(profile.reasons["load"])
    print_json(profile.json_dict())
    return 0


def profile_table(args: argparse.Namespace) -> int:
    from poseagent.tables.profiles import ProfileJob

    if args.images:
        raise CommandError("give either IMAGE0 IMAGE1 or --data, not both")
    if args.out is None:
        raise CommandError("--data needs --out (the Parquet table to write)")
    if args.groups != "all" or args.long_side != PROFILE_LONG_SIDE:
        raise CommandError(
            "profile tables are built with all groups at 640 px (the columns the "
            "ranker reads); select groups when reading the table"
        )
    try:
        dataset = load_dataset(args.data)
    except DatasetFormatError as e:
        raise CommandError(str(e)) from e
    report = build_table(
        ProfileJob(dataset.name),
        dataset.pairs,
        args.out,
        workers=args.workers,
        progress=not args.quiet,
        limit=args.limit,
    )
    print(
        f"{report.table_path}: {report.pairs_run} of {report.pairs_total} pairs profiled, "
        f"{report.rows_written} rows written in {report.seconds:.1f} s"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    return profile_table(args) if args.data is not None else profile_pair(args)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "profile",
        help="feature profile of an image pair (JSON) or of a data set (table)",
        description="Profile one pair (IMAGE0 IMAGE1 --K0 --K1) and print it as JSON, or "
        "profile every pair of a data set (--data, --out) into a resumable table.",
    )
    parser.add_argument("images", nargs="*", metavar="IMAGE", help="IMAGE0 IMAGE1")
    parser.add_argument("--K0", help="intrinsics of image 0: fx,fy,cx,cy or nine numbers")
    parser.add_argument("--K1", help="intrinsics of image 1: fx,fy,cx,cy or nine numbers")
    parser.add_argument(
        "--groups",
        default="all",
        help=f"comma-separated feature groups ({', '.join(GROUP_CHOICES)})",
    )
    parser.add_argument(
        "--long-side",
        type=positive_int,
        default=PROFILE_LONG_SIDE,
        help="long side (px) the profile is computed at",
    )
    parser.add_argument("--data", type=Path, help="a pairs.jsonl data-set folder to profile")
    parser.add_argument("--out", type=Path, help="the Parquet profile table to write")
    parser.add_argument("--limit", type=positive_int, help="profile at most this many new pairs")
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)
