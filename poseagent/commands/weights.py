"""``poseagent weights``: every estimator, available or not, and why."""

from __future__ import annotations

import argparse

from poseagent.commands._common import print_json
from tools.estimators.weights import ENV_ALLOW_DOWNLOAD, ENV_WEIGHTS, weights_report


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "weights",
        help="list every estimator with available/unavailable and why",
        description=f"List every registered estimator (built-in and plugins) with whether its "
        f"weights are found, and where or why not. Weights are looked for in an "
        f"explicit path, ${ENV_WEIGHTS}, installed wheels and the torch hub cache; "
        f"downloads happen only with {ENV_ALLOW_DOWNLOAD}=1.",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    report = weights_report()
    if args.json:
        print_json([entry.model_dump(mode="json") for entry in report])
        return 0
    width = max(len(entry.estimator) for entry in report)
    for entry in report:
        state = "available" if entry.available else "unavailable"
        default = "default" if entry.default else "       "
        print(f"{entry.estimator:<{width}}  {state:<11}  {default}  {entry.reason}")
    return 0
