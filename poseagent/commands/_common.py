"""Argument helpers shared by sub-commands (intrinsics parsing, policy options, JSON output)."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np
from pydantic import ValidationError

from policies.fallback import FallbackConfig
from poseagent.errors import CommandError
from tools.core.argtypes import positive_int

POLICY_OPTIONS = {"K": "--K", "tau_R": "--tau-r", "tau_t": "--tau-t"}
"""FallbackConfig field → the command-line option that sets it."""


def add_policy_options(parser: argparse.ArgumentParser) -> None:
    """``--K``, ``--tau-r``, ``--tau-t`` with :class:`FallbackConfig`'s defaults."""
    defaults = FallbackConfig()
    parser.add_argument(
        "--K",
        type=positive_int,
        default=defaults.K,
        help="estimator budget per pair (default: %(default)s)",
    )
    parser.add_argument(
        "--tau-r",
        type=float,
        default=defaults.tau_R,
        help="accept threshold on the predicted rotation error, degrees (default: %(default)s)",
    )
    parser.add_argument(
        "--tau-t",
        type=float,
        default=defaults.tau_t,
        help="accept threshold on the predicted translation error, degrees (default: %(default)s)",
    )


def policy_option_error(error: ValidationError) -> CommandError:
    """A :class:`FallbackConfig` validation error as a command error naming the option."""
    first = error.errors()[0]
    field = str(first["loc"][0]) if first["loc"] else ""
    option = POLICY_OPTIONS.get(field, field)
    return CommandError(
        f"{option}: {first['msg'][0].lower()}{first['msg'][1:]}, got {first['input']!r}"
    )


def policy_from_args(args: argparse.Namespace) -> FallbackConfig:
    """The policy of ``--K``/``--tau-r``/``--tau-t`` (see :func:`add_policy_options`)."""
    try:
        return FallbackConfig(K=args.K, tau_R=args.tau_r, tau_t=args.tau_t)
    except ValidationError as e:
        raise policy_option_error(e) from e


def parse_intrinsics(text: str, name: str) -> list[list[float]]:
    """Parse ``fx,fy,cx,cy`` or nine comma-separated numbers (row-major 3×3) into K."""
    try:
        values = [float(v) for v in text.replace(" ", ",").split(",") if v]
    except ValueError as e:
        raise CommandError(f"{name}: expected numbers separated by commas, got {text!r}") from e
    if len(values) == 4:
        fx, fy, cx, cy = values
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=float)
    elif len(values) == 9:
        K = np.array(values, dtype=float).reshape(3, 3)
    else:
        raise CommandError(f"{name}: expected 4 values (fx,fy,cx,cy) or 9 (3x3), got {len(values)}")
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CommandError(f"{name}: focal lengths must be finite and > 0, got {K.tolist()}")
    return K.tolist()


def print_json(payload: Any) -> None:
    print(json.dumps(payload, indent=2, sort_keys=False))
