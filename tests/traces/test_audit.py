"""Audit: real traces pass; each planted violation is caught and named."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from poseagent.cli import main
from poseagent.traces.audit import audit_trace

Event = dict[str, Any]


def _events(path: Path) -> list[Event]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _write(events: list[Event], path: Path) -> Path:
    for seq, event in enumerate(events):
        event["seq"] = seq  # keep seq consecutive so only the planted violation shows
    path.write_text("".join(json.dumps(e) + "\n" for e in events))
    return path


def _checks(path: Path) -> set[str]:
    return {v.check for v in audit_trace(path).violations}


def test_recorded_traces_pass(trace_dir: Path) -> None:
    for path in sorted(trace_dir.glob("*.jsonl")):
        report = audit_trace(path)
        assert report.status == "ok", report.violations
    assert main(["trace", "audit", str(trace_dir)]) == 0


def test_committed_examples_pass() -> None:
    examples = Path(__file__).resolve().parents[2] / "traces" / "examples"
    paths = sorted(examples.glob("*.jsonl"))
    assert len(paths) >= 2
    for path in paths:
        assert audit_trace(path).status == "ok", path


def test_missing_tool_result_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    events = _events(trace_dir / "pair1.jsonl")
    index = next(i for i, e in enumerate(events) if e["kind"] == "tool_result")
    del events[index]
    path = _write(events, tmp_path / "missing.jsonl")
    report = audit_trace(path)
    assert report.status == "violations"
    assert any(v.check == "calls" and "answered 0 times" in v.message for v in report.violations)


def test_decision_contradicting_thresholds_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    events = _events(trace_dir / "pair0.jsonl")
    accept = next(e for e in events if e["kind"] == "decision" and e["name"] == "accept")
    # The recorded predicted errors do not pass this threshold: 'accept' contradicts it.
    accept["payload"]["tau_R"] = 1e-4
    report = audit_trace(_write(events, tmp_path / "contradiction.jsonl"))
    policy = [v for v in report.violations if v.check == "policy"]
    assert any("recomputed" in v.message for v in policy), report.violations


def test_flipped_decision_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    events = _events(trace_dir / "pair1.jsonl")
    first = next(e for e in events if e["kind"] == "decision" and e["source"] == "policy")
    assert first["name"] == "continue"
    first["name"] = "accept"
    assert "policy" in _checks(_write(events, tmp_path / "flipped.jsonl"))


def test_final_pose_not_the_chosen_one_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    events = _events(trace_dir / "pair0.jsonl")
    end = events[-1]
    end["final"]["cam1_from_cam0"]["t"] = [0.0, 0.0, 1.0]
    report = audit_trace(_write(events, tmp_path / "pose.jsonl"))
    assert any(v.check == "final" and "pose" in v.message for v in report.violations)


def test_budget_exceeded_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    events = _events(trace_dir / "pair1.jsonl")
    assert sum(e["kind"] == "tool_call" and e["name"].startswith("estimate_") for e in events) == 2
    events[0]["planner_config"]["policy"]["K"] = 1
    assert "budget" in _checks(_write(events, tmp_path / "budget.jsonl"))


def test_negative_duration_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    events = _events(trace_dir / "pair0.jsonl")
    next(e for e in events if e["kind"] == "tool_result")["duration_s"] = -1.0
    assert "durations" in _checks(_write(events, tmp_path / "durations.jsonl"))


def test_schema_violation_is_caught(trace_dir: Path, tmp_path: Path) -> None:
    path = tmp_path / "schema.jsonl"
    text = (trace_dir / "pair0.jsonl").read_text()
    lines = text.splitlines()
    record = json.loads(lines[1])
    record["step"] = "one"  # a string where the schema wants an integer
    lines[1] = json.dumps(record)
    path.write_text("\n".join(lines) + "\n")
    report = audit_trace(path)
    assert report.status == "corrupt"  # the event models refuse it before the schema is read


def test_truncated_file_is_incomplete_not_corrupt(
    trace_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = (trace_dir / "pair1.jsonl").read_bytes()
    cut = tmp_path / "cut.jsonl"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # mid-line, as a killed writer leaves it
    report = audit_trace(cut)
    assert report.status == "incomplete"
    assert report.violations == []
    assert report.truncated_line is not None
    assert main(["trace", "audit", str(cut)]) == 1
    assert main(["trace", "audit", "--allow-incomplete", str(cut)]) == 0
    capsys.readouterr()
    assert main(["trace", "audit", "--json", str(cut)]) == 1
    payload = json.loads(capsys.readouterr().out)
    assert payload["incomplete"] == 1 and payload["reports"][0]["status"] == "incomplete"


def test_garbage_in_the_middle_is_corrupt(trace_dir: Path, tmp_path: Path) -> None:
    lines = (trace_dir / "pair0.jsonl").read_text().splitlines()
    lines[2] = "{not json"
    path = tmp_path / "corrupt.jsonl"
    path.write_text("\n".join(lines) + "\n")
    assert audit_trace(path).status == "corrupt"


def test_json_report_lists_violations(
    trace_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    events = _events(trace_dir / "pair0.jsonl")
    events[-1]["final"]["estimator"] = "orb_teblid"
    path = _write(events, tmp_path / "named.jsonl")
    assert main(["trace", "audit", "--json", str(path)]) == 1
    payload = json.loads(capsys.readouterr().out)
    checks = {v["check"] for v in payload["reports"][0]["violations"]}
    assert "final" in checks
