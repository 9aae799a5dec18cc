from pathlib import Path

import pytest

from poseagent.cli import main


def test_run_on_a_data_set_writes_traces_results_and_summary(
    sample_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code = main(
        [
            "run",
            "--data",
            str(sample_dir),
            "--limit",
            "3",
            "--estimators",
            "sift",
            "--planner",
            "fixed",
            "--verifier",
            "none",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    assert len(list((out / "traces").glob("*.jsonl"))) == 3
    assert len((out / "results.jsonl").read_text().splitlines()) == 3
    printed = capsys.readouterr().out
    assert "| 3 |" in printed and "AUC@5" in printed
    assert (out / "summary.md").read_text().startswith("# PoseAgent run")


def test_run_one_pair_prints_json(
    sample_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    images = sorted((sample_dir / "images").iterdir())
    code = main(
        [
            "run",
            str(images[0]),
            str(images[1]),
            "--K0",
            "535.4,539.2,320.1,247.6",
            "--K1",
            "535.4,539.2,320.1,247.6",
            "--estimators",
            "sift",
            "--planner",
            "fixed",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    assert '"estimator": "sift"' in capsys.readouterr().out
    assert (tmp_path / "pair.trace.jsonl").is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "a.png", "b.png", "--K0", "1,2,3", "--K1", "1,1,1,1"], "--K0: expected 4"),
        (["run", "a.png", "b.png", "--K0", "0,1,1,1", "--K1", "1,1,1,1"], "focal"),
        (["run", "a.png"], "IMAGE0 IMAGE1"),
        (["run", "--data", "nowhere"], "no pairs.jsonl"),
        (["run", "--data", ".", "--estimators", "nope"], "unknown estimator 'nope'"),
    ],
)
def test_bad_arguments_give_one_line_errors(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], sample_dir: Path
) -> None:
    if "--data" in argv and argv[argv.index("--data") + 1] == ".":
        argv[argv.index("--data") + 1] = str(sample_dir)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
