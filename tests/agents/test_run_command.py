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


def test_a_batch_survives_bad_pairs_and_names_each_failure(
    sample_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json
    import shutil

    import cv2
    import numpy as np

    data = tmp_path / "mixed"
    (data / "images").mkdir(parents=True)
    good = [json.loads(line) for line in (sample_dir / "pairs.jsonl").read_text().splitlines()[:2]]
    for record in good:
        for field in ("image0", "image1"):
            shutil.copy(sample_dir / record[field], data / record[field])
    blank = np.full((240, 320), 128, np.uint8)
    cv2.imwrite(str(data / "images" / "blank.png"), blank)
    missing = {**good[0], "pair_id": "missing_image", "image1": "images/nowhere.png"}
    textureless = {
        **good[0],
        "pair_id": "textureless",
        "image0": "images/blank.png",
        "image1": "images/blank.png",
    }
    bad_k = {**good[1], "pair_id": "bad_intrinsics", "K0": [[-5, 0, 1], [0, 5, 1], [0, 0, 1]]}
    lines = [good[0], missing, textureless, bad_k, good[1]]
    text = "\n".join(json.dumps(r) for r in lines) + "\n{not json\n"
    (data / "pairs.jsonl").write_text(text)

    out = tmp_path / "run"
    argv = ["run", "--data", str(data), "--estimators", "sift", "--planner", "fixed"]
    code = main([*argv, "--verifier", "none", "--out", str(out), "--quiet"])
    assert code == 0
    results = {
        r["pair_id"]: r for r in map(json.loads, (out / "results.jsonl").read_text().splitlines())
    }
    assert len(results) == 6
    assert results[good[0]["pair_id"]]["status"] == "ok"
    assert results[good[1]["pair_id"]]["status"] == "ok"
    assert "not found" in results["missing_image"]["executed"][0]["message"]
    assert results["textureless"]["status"] == "failed"
    assert results["textureless"]["reason"].startswith("no estimator returned a pose (sift: ")
    assert "bad_intrinsics" in results and "K0" in results["bad_intrinsics"]["reason"]
    assert "invalid JSON" in results["line 6"]["reason"]
    summary = (out / "summary.md").read_text()
    for pair_id in ("missing_image", "textureless", "bad_intrinsics", "line 6"):
        assert f"`{pair_id}`" in summary
    assert "| 6 |" in capsys.readouterr().out


def test_a_pair_that_crashes_the_agent_is_reported_and_the_batch_goes_on(
    sample_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from agents.pose_agent import AgentResult, PoseAgent
    from tools.core.pair import ImagePair

    original = PoseAgent.run
    first = json.loads((sample_dir / "pairs.jsonl").read_text().splitlines()[0])["pair_id"]

    def crash_on_first(
        self: PoseAgent, pair: ImagePair, trace_path: str | Path | None = None
    ) -> AgentResult:
        if pair.pair_id == first:
            raise RuntimeError("planted bug")
        return original(self, pair, trace_path=trace_path)

    monkeypatch.setattr(PoseAgent, "run", crash_on_first)
    out = tmp_path / "run"
    argv = ["run", "--data", str(sample_dir), "--limit", "2", "--estimators", "sift"]
    assert (
        main([*argv, "--planner", "fixed", "--verifier", "none", "--out", str(out), "--quiet"]) == 0
    )
    results = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["status"] for r in results] == ["failed", "ok"]
    assert results[0]["reason"] == "internal error: RuntimeError: planted bug"
    assert results[0]["e_R"] == 180.0  # a crash scores as a failure, it is not dropped
    assert f"`{first}`: internal error" in (out / "summary.md").read_text()


def test_a_batch_resumes_or_starts_over_but_never_overwrites_silently(
    sample_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from agents.pose_agent import AgentResult, PoseAgent
    from tools.core.pair import ImagePair

    ran: list[str] = []

    def record(
        self: PoseAgent, pair: ImagePair, trace_path: str | Path | None = None
    ) -> AgentResult:
        ran.append(pair.pair_id)
        assert trace_path is not None
        Path(trace_path).write_text("{}\n")
        return AgentResult.failure(pair, "scripted", trace_path=str(trace_path))

    monkeypatch.setattr(PoseAgent, "run", record)
    out = tmp_path / "run"
    base = ["run", "--data", str(sample_dir), "--estimators", "sift", "--planner", "fixed"]
    base += ["--verifier", "none", "--out", str(out), "--quiet"]
    ids = [
        json.loads(line)["pair_id"]
        for line in (sample_dir / "pairs.jsonl").read_text().splitlines()
    ]

    assert main([*base, "--limit", "2"]) == 0
    assert ran == ids[:2]
    # Running into a folder with results again is refused: nothing is lost by accident.
    assert main([*base, "--limit", "3"]) == 2
    assert len((out / "results.jsonl").read_text().splitlines()) == 2
    # A killed run leaves a torn last line; --resume skips it and runs only what is missing.
    with (out / "results.jsonl").open("a") as handle:
        handle.write('{"pair_id": "torn')
    ran.clear()
    assert main([*base, "--limit", "3", "--resume"]) == 0
    assert ran == [ids[2]]
    results = [
        json.loads(line)["pair_id"]
        for line in (out / "results.jsonl").read_text().split("\n")
        if line
    ]
    assert results == ids[:3]
    assert "3 pairs (2 kept from the earlier run, 1 run now)" in (out / "summary.md").read_text()
    # A smaller selection on resume runs nothing and drops no earlier result.
    ran.clear()
    assert main([*base, "--limit", "1", "--resume"]) == 0
    assert ran == []
    assert len((out / "results.jsonl").read_text().splitlines()) == 3
    # --overwrite starts over: old results and traces go.
    ran.clear()
    assert main([*base, "--limit", "1", "--overwrite"]) == 0
    assert ran == ids[:1]
    assert len((out / "results.jsonl").read_text().splitlines()) == 1
    assert len(list((out / "traces").glob("*.jsonl"))) == 1
