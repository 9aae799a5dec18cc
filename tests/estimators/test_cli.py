"""``poseagent estimate`` and ``poseagent weights``."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from poseagent.commands import COMMANDS, estimate, weights
from poseagent.errors import CommandError
from tools.estimators.registry import estimator_names

SAMPLE = Path(__file__).resolve().parents[2] / "poseagent" / "sample" / "tum_fr3_office_small"
IMAGE0 = SAMPLE / "images" / "1341847981.726650.png"
IMAGE1 = SAMPLE / "images" / "1341847982.730674.png"
TUM_K = "535.4,539.2,320.1,247.6"


def run_cli(argv: Sequence[str]) -> int:
    """Parse and run like ``poseagent.cli.main``, with only the commands under test."""
    parser = argparse.ArgumentParser(prog="poseagent")
    subparsers = parser.add_subparsers(dest="command", required=True)
    estimate.register(subparsers)
    weights.register(subparsers)
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_commands_are_listed() -> None:
    assert {"estimate", "weights"} <= set(COMMANDS)


def test_estimate_prints_the_candidate(capsys: pytest.CaptureFixture[str]) -> None:
    code = run_cli(
        [
            "estimate",
            str(IMAGE0),
            str(IMAGE1),
            "--K0",
            TUM_K,
            "--estimator",
            "sift",
            "--option",
            "max_keypoints=2000",
        ]
    )
    payload = json.loads(capsys.readouterr().out)
    assert code == 0
    candidate = payload["candidate"]
    assert candidate["estimator"] == "sift" and candidate["status"] == "ok"
    assert len(candidate["cam1_from_cam0"]["R"]) == 3
    assert "correspondences" not in payload


def test_estimate_can_print_correspondences(capsys: pytest.CaptureFixture[str]) -> None:
    run_cli(
        [
            "estimate",
            str(IMAGE0),
            str(IMAGE1),
            "--K0",
            TUM_K,
            "--K1",
            TUM_K,
            "--estimator",
            "orb_teblid",
            "--correspondences",
        ]
    )
    payload = json.loads(capsys.readouterr().out)
    assert len(payload["correspondences"]["points0"]) == payload["candidate"]["num_matches"]


def test_estimator_choices_come_from_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        run_cli(["estimate", str(IMAGE0), str(IMAGE1), "--K0", TUM_K, "--estimator", "sift2"])
    error = capsys.readouterr().err
    assert "sift2" in error and "aliked_lightglue" in error


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--option", "ratoi=0.5"], "unknown option 'ratoi'"),
        (["--option", "novalue"], "KEY=VALUE"),
    ],
)
def test_estimate_user_errors(argv: list[str], message: str) -> None:
    with pytest.raises(CommandError, match=message):
        run_cli(["estimate", str(IMAGE0), str(IMAGE1), "--K0", TUM_K, "--estimator", "sift", *argv])


def test_estimate_missing_image_is_a_user_error(tmp_path: Path) -> None:
    with pytest.raises(CommandError, match="not found"):
        run_cli(
            ["estimate", str(tmp_path / "x.png"), str(IMAGE1), "--K0", TUM_K, "--estimator", "sift"]
        )


def test_weights_lists_every_estimator(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["weights"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == estimator_names()
    loftr = next(line for line in lines if line.startswith("loftr"))
    assert "unavailable" in loftr and "loftr_outdoor.ckpt" in loftr


def test_weights_json(capsys: pytest.CaptureFixture[str]) -> None:
    run_cli(["weights", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert {entry["estimator"] for entry in report} == set(estimator_names())
    assert all({"available", "reason", "default"} <= set(entry) for entry in report)
