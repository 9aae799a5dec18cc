"""``poseagent eval``: the evaluation report (markdown + PNG) from the cached tables."""

from __future__ import annotations

import argparse
from pathlib import Path

from poseagent.commands._common import add_policy_options, policy_from_args
from poseagent.errors import CommandError
from tools.core.argtypes import positive_int


def run(args: argparse.Namespace) -> int:
    from poseagent.evaluation.report import write_report
    from poseagent.ranking.data import TableError
    from poseagent.verification.replay import REPLAY_DIR, ReplayUnavailableError

    if not args.predictions.is_file():
        raise CommandError(
            f"no verifier predictions at {args.predictions}: run "
            "`poseagent verify eval --tables ... --out ...` first"
        )
    policy = policy_from_args(args)
    beside = args.predictions.parent / REPLAY_DIR
    if args.no_replay:
        replay = None
    elif args.replay is not None:
        replay = args.replay
    else:
        replay = beside if (beside / "replay.json").is_file() else None
    try:
        path = write_report(args.tables, args.predictions, args.out, policy, args.folds, replay)
    except (TableError, ValueError, ReplayUnavailableError) as e:
        raise CommandError(str(e)) from e
    print(path.read_text(encoding="utf-8"))
    print(f"report written to {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="evaluation report from the cached tables")
    parser.add_argument("--tables", type=Path, default=Path("data/tables"))
    parser.add_argument(
        "--predictions",
        type=Path,
        default=Path("runs/verify_eval/predictions.csv"),
        help="out-of-fold verifier predictions (from `poseagent verify eval`)",
    )
    parser.add_argument(
        "--replay",
        type=Path,
        help="geometric verifier replay folder: the policy sees each step's prediction made "
        "with only the candidates executed before it, as in the agent (default: the "
        "geometric_replay folder beside --predictions, when there is one)",
    )
    parser.add_argument(
        "--no-replay",
        action="store_true",
        help="use one prediction per candidate (made with all candidates known) in the loop",
    )
    parser.add_argument("--out", type=Path, default=Path("runs/eval"))
    parser.add_argument("--folds", type=positive_int, default=5, help="scene-grouped folds")
    add_policy_options(parser)
    parser.set_defaults(func=run)
