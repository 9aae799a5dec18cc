"""``poseagent baseline``: all three baselines end to end through a FAKE transport."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from agents.vlm.fake import FakeTransport, fake_text, timed_out
from poseagent import cli
from poseagent.commands import baseline


def _always(response: Any) -> FakeTransport:
    """A FAKE transport answering every call with ``response`` (a dict or a function)."""

    class _Forever(FakeTransport):
        def create(self, request: Mapping[str, Any], timeout_s: float) -> dict[str, Any]:
            self.steps.append(response)
            return super().create(request, timeout_s)

    return _Forever([])


def _install(monkeypatch: pytest.MonkeyPatch, transport: FakeTransport) -> None:
    monkeypatch.setattr(baseline, "make_transport", lambda: transport)
    monkeypatch.setattr(baseline, "sleep", lambda seconds: None)  # backoff without waiting


def _run(sample_dir: Path, out: Path, name: str, *extra: str) -> int:
    return cli.main(
        [
            "baseline",
            name,
            "--data",
            str(sample_dir),
            "--limit",
            "2",
            "--out",
            str(out),
            "--quiet",
            "--model",
            "claude-test",
            *extra,
        ]
    )


@pytest.mark.parametrize("name", ["vlm-ranker", "vlm-ranker-verified"])
def test_ranker_baselines_write_run_outputs(
    name: str,
    sample_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    transport = _always(fake_text('{"ranking": ["orb_teblid", "sift"]}'))
    _install(monkeypatch, transport)
    out = tmp_path / name
    assert _run(sample_dir, out, name) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0].startswith(f"{name} on 2 pairs with claude-test: about 2 calls")
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["route"] for r in rows] == [["orb_teblid", "sift"]] * 2
    assert len(list((out / "traces").glob("*.jsonl"))) == 2
    summary = (out / "summary.md").read_text()
    assert (
        summary.startswith("# PoseAgent run") and "AUC@5" in summary and "VLM calls: 2" in summary
    )
    assert transport.calls == 2


def test_the_coder_baseline_writes_run_outputs(
    sample_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # FAKE: the first turn of each pair answers without code; the second pair's call times out.
    transport = FakeTransport(
        [
            fake_text('{"R": [[1,0,0],[0,1,0],[0,0,1]], "t": [1,0,0]}'),
            timed_out(),
            timed_out(),
            timed_out(),
            timed_out(),
            timed_out(),
        ]
    )
    _install(monkeypatch, transport)
    out = tmp_path / "coder"
    assert _run(sample_dir, out, "vlm-coder", "--max-turns", "2") == 0
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "VLM call failed" in rows[1]["reason"] and rows[0]["estimator"] == "vlm_coder"
    assert (out / "summary.md").is_file() and len(list((out / "traces").glob("*.jsonl"))) == 2


def test_without_an_api_key_it_is_one_clear_line(
    sample_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.delenv("ANTHROPIC_API_KEY", raising=False)
    assert _run(sample_dir, tmp_path, "vlm-ranker") == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "ANTHROPIC_API_KEY is not set" in err
    assert "Traceback" not in err


def test_above_the_cost_limit_it_refuses_without_yes(
    sample_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    transport = FakeTransport([])
    _install(monkeypatch, transport)
    assert _run(sample_dir, tmp_path, "vlm-ranker", "--confirm-above", "0") == 2
    assert "pass --yes" in capsys.readouterr().err and transport.calls == 0


def test_yes_skips_the_question(
    sample_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _install(monkeypatch, _always(fake_text('{"ranking": ["sift", "orb_teblid"]}')))
    assert (
        _run(sample_dir, tmp_path, "vlm-ranker", "--confirm-above", "0", "--yes", "--limit", "1")
        == 0
    )


def test_a_resumed_baseline_pays_only_for_the_pairs_still_to_run(
    sample_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    transport = _always(fake_text('{"ranking": ["orb_teblid", "sift"]}'))
    _install(monkeypatch, transport)
    out = tmp_path / "vlm-ranker"
    # An earlier run that did the first pair only.
    record = json.loads((sample_dir / "pairs.jsonl").read_text().splitlines()[0])
    record["image0"] = str(sample_dir / record["image0"])
    record["image1"] = str(sample_dir / record["image1"])
    first = tmp_path / "first"
    first.mkdir()
    (first / "pairs.jsonl").write_text(json.dumps(record) + "\n")
    assert _run(first, out, "vlm-ranker") == 0
    assert transport.calls == 1
    assert _run(sample_dir, out, "vlm-ranker") == 2  # results there: refused, no call made
    assert transport.calls == 1
    capsys.readouterr()
    assert _run(sample_dir, out, "vlm-ranker", "--resume") == 0
    assert capsys.readouterr().out.splitlines()[0].startswith("vlm-ranker on 1 pairs")
    assert transport.calls == 2
    assert len((out / "results.jsonl").read_text().splitlines()) == 2
