"""The policy's command-line options: one set of defaults, bad values named, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from policies.fallback import FallbackConfig
from poseagent.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "traces" / "examples" / "accept.jsonl"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["eval", "--predictions", str(EXAMPLE), "--K", "0"], "--K: input should be greater"),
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
