"""The shared argparse number types: the range is enforced and the message says what was given."""

from __future__ import annotations

import argparse
from collections.abc import Callable

import pytest

from tools.core.argtypes import non_negative_float, non_negative_int, positive_float, positive_int


@pytest.mark.parametrize(
    ("convert", "good", "bad"),
    [
        (positive_int, {"1": 1, "12": 12}, ["0", "-3", "1.5", "x"]),
        (non_negative_int, {"0": 0, "7": 7}, ["-1", "x"]),
        (positive_float, {"0.5": 0.5, "3": 3.0}, ["0", "-1", "nan", "inf", "x"]),
        (non_negative_float, {"0": 0.0, "2.5": 2.5}, ["-0.1", "nan", "-inf", "x"]),
    ],
)
def test_the_range_is_enforced(
    convert: Callable[[str], float], good: dict[str, float], bad: list[str]
) -> None:
    for text, value in good.items():
        assert convert(text) == value
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError, match=r"expected .*, got"):
            convert(text)
