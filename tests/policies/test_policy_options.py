"""Command-line options: one set of policy defaults; bad values are named, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from policies.fallback import FallbackConfig
from poseagent.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "traces" / "examples" / "accept.jsonl"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["eval", "--predictions", str(EXAMPLE), "--tau-r", "0"],
            "--tau-r: input should be greater",
        ),
        (
            ["run", "a.png", "b.png", "--K0", "1,1,1,1", "--K1", "1,1,1,1", "--tau-r", "-1"],
            "--tau-r: input should be greater than 0, got -1.0",
        ),
        (["trace", "replay", str(EXAMPLE), "--tau-t", "0"], "--tau-t: input should be greater"),
    ],
)
def test_a_bad_policy_value_is_a_command_error_naming_the_option(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_run_and_eval_default_to_the_policy_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    defaults = FallbackConfig()
    for command in ("run", "eval"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert f"(default: {defaults.K})" in text
        assert f"(default: {defaults.tau_R})" in text and f"(default: {defaults.tau_t})" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--data", "x", "--limit", "-1"], "--limit: expected a positive integer, got -1"),
        (["eval", "--K", "0"], "--K: expected a positive integer, got 0"),
        (["trace", "replay", str(EXAMPLE), "--K", "0"], "--K: expected a positive integer, got 0"),
        (["table", "build", "x", "--out", "y", "--workers", "0"], "--workers: expected a positive"),
        (["verify", "eval", "--out", "x", "--synthetic-per-pair", "-2"], "an integer ≥ 0, got -2"),
        (["rank", "eval", "--out", "x", "--folds", "five"], "--folds: expected a positive integer"),
        # A negative time limit used to record every estimator as failed in the table.
        (["table", "build", "x", "--out", "y", "--time-limit", "-1"], "expected a number > 0"),
        (["run", "--data", "x", "--tool-time-limit", "nan"], "expected a number > 0, got nan"),
    ],
)
def test_counts_must_be_positive_before_anything_runs(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # A negative --limit used to slice pairs[:-1] and run all but the last pair.
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    assert message in capsys.readouterr().err


def test_one_fold_is_refused_with_the_reason(capsys: pytest.CaptureFixture[str]) -> None:
    tables = Path(__file__).resolve().parents[2] / "data" / "tables"
    argv = ["rank", "eval", "--tables", str(tables), "--sets", "tum_fr3_office_small"]
    assert main([*argv, "--folds", "1", "--out", "unused", "--quiet"]) == 2
    assert "needs at least 2 folds" in capsys.readouterr().err
