"""``poseagent estimate IMAGE0 IMAGE1 --K0 ... --K1 ... [--estimator NAME]``: one pose as JSON."""

from __future__ import annotations

import argparse
import json
from typing import Any

from poseagent.commands._common import parse_intrinsics, print_json
from poseagent.errors import CommandError
from tools.core.images import ImageLoadError, load_rgb
from tools.estimators.registry import create_estimator, estimator_names

DEFAULT_ESTIMATOR = "aliked_lightglue"


def _parse_option(text: str) -> tuple[str, Any]:
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise CommandError(f"--option: expected KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw  # a bare string such as a path
    return key, value


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "estimate",
        help="estimate the relative pose cam1_from_cam0 of two images",
        description="Estimate the relative pose cam1_from_cam0 (x1 = R x0 + t, unit t) of two "
        "images with one estimator and print the candidate as JSON. Exits 0 when "
        "a pose was found and 1 otherwise (the JSON says why).",
    )
    parser.add_argument("image0", help="path of image 0")
    parser.add_argument("image1", help="path of image 1")
    parser.add_argument(
        "--K0", required=True, help="intrinsics of image 0: fx,fy,cx,cy or 9 values"
    )
    parser.add_argument("--K1", help="intrinsics of image 1 (default: same as --K0)")
    parser.add_argument(
        "--estimator",
        default=DEFAULT_ESTIMATOR,
        choices=estimator_names(),
        metavar="NAME",
        help=f"one of: {', '.join(estimator_names())} (default: {DEFAULT_ESTIMATOR})",
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="estimator option override, value as JSON (e.g. long_side=1024, "
        'solver={"max_epipolar_error":2}); repeatable',
    )
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed (default 0)")
    parser.add_argument(
        "--correspondences",
        action="store_true",
        help="also print the matched pixels and inlier mask",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    K0 = parse_intrinsics(args.K0, "--K0")
    K1 = parse_intrinsics(args.K1, "--K1") if args.K1 else K0
    overrides = dict(_parse_option(text) for text in args.option)
    try:
        estimator = create_estimator(args.estimator, **overrides)
    except ValueError as e:
        raise CommandError(str(e)) from e
    try:
        image0, image1 = load_rgb(args.image0), load_rgb(args.image1)
    except ImageLoadError as e:
        raise CommandError(str(e)) from e
    try:
        result = estimator.estimate(image0, image1, K0, K1, seed=args.seed)
    except ValueError as e:  # malformed intrinsics
        raise CommandError(str(e)) from e
    payload: dict[str, Any] = {"candidate": result.candidate.model_dump(mode="json")}
    if args.correspondences:
        payload["correspondences"] = (
            None
            if result.correspondences is None
            else result.correspondences.model_dump(mode="json")
        )
    print_json(payload)
    return 0 if result.candidate.ok else 1
