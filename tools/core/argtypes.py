"""argparse ``type=`` converters for numbers with a valid range, shared by every command.

A bad value stops the command in argparse, with the option's name, before anything runs:
``argument --limit: expected a positive integer, got -1``.
"""

from __future__ import annotations

import argparse
import math


def positive_int(text: str) -> int:
    """An integer ≥ 1 (counts, limits, workers, folds, threads)."""
    return _int_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    """An integer ≥ 0."""
    return _int_at_least(text, 0, "an integer ≥ 0")


def positive_float(text: str) -> float:
    """A finite number > 0 (time limits, seconds)."""
    value = _finite(text, "a number > 0")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {value:g}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number ≥ 0 (angles, gaps)."""
    value = _finite(text, "a finite number ≥ 0")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number ≥ 0, got {value:g}")
    return value


def _int_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
    return value


def _finite(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {value:g}")
    return value
