"""Traces: JSONL round trip, readable prefixes after a crash, elided images, the schema file."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import jsonschema
import pytest
from agentkit_toys import SumUntilPlanner, toy_registry, user

from agentkit.errors import TraceFormatError
from agentkit.executor import LiveExecutor
from agentkit.loop import AgentLoop, RunResult
from agentkit.messages import Base64Source, ImageBlock, Message
from agentkit.trace import (
    TRACE_EVENT_ADAPTER,
    MessageEvent,
    RunEnd,
    RunStart,
    TraceWriter,
    canonical_events,
    read_trace,
    render_schema,
)
from agentkit.trace_schema import default_schema_path
from agentkit.trace_schema import main as schema_main

SCHEMA_PATH = default_schema_path()


def recorded_run(path: Path, target: int = 3) -> RunResult:
    loop = AgentLoop(SumUntilPlanner(target=target), LiveExecutor(toy_registry()))
    return loop.run(user("count"), seed=3, trace_path=path)


def test_trace_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    result = recorded_run(path)
    read = read_trace(path)
    assert read.complete and read.truncated_line is None
    assert read.events == result.events  # same models, timings included
    assert [e.seq for e in read.events] == list(range(len(read.events)))
    assert all(b.t >= a.t for a, b in zip(read.events, read.events[1:], strict=False))
    lines = path.read_text().splitlines()
    assert len(lines) == len(result.events)
    assert json.loads(lines[0])["kind"] == "run_start"


def test_writer_flushes_each_event(tmp_path: Path) -> None:
    path = tmp_path / "partial.jsonl"
    with TraceWriter(path) as writer:
        event = TRACE_EVENT_ADAPTER.validate_python(
            {"kind": "error", "seq": 0, "t": 0.0, "step": 0, "error": {"kind": "x"}}
        )
        writer.write(event)
        # Readable before close: a crash here would leave this line.
        assert read_trace(path).events == [event]
    assert not read_trace(path).complete


def test_trace_cut_in_the_last_line_parses_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    recorded_run(path)
    data = path.read_bytes()
    last_line_start = data.rstrip(b"\n").rfind(b"\n") + 1
    cut = last_line_start + (len(data) - last_line_start) // 2
    path.write_bytes(data[:cut])
    read = read_trace(path)
    total = data.count(b"\n")
    assert not read.complete
    assert read.truncated_line == total
    assert len(read.events) == total - 1
    assert not isinstance(read.events[-1], RunEnd)


def test_trace_cut_in_a_middle_line_keeps_the_prefix(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    recorded_run(path)
    lines = path.read_bytes().split(b"\n")
    prefix = b"\n".join(lines[:4]) + b"\n" + lines[4][: len(lines[4]) // 2]
    path.write_bytes(prefix)
    read = read_trace(path)
    assert (len(read.events), read.truncated_line, read.complete) == (4, 5, False)


def test_corrupt_middle_line_is_an_error_naming_the_line(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    recorded_run(path)
    lines = path.read_bytes().split(b"\n")
    lines[4] = lines[4][: len(lines[4]) // 2] + lines[4][len(lines[4]) // 2 + 5 :]
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(TraceFormatError, match="line 5 is not a trace event"):
        read_trace(path)
    lines[4] = b'{"kind": "tool_call", "seq": 4}'
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(TraceFormatError, match="line 5"):
        read_trace(path)


def test_base64_images_are_elided_from_traces(tmp_path: Path) -> None:
    data = base64.b64encode(b"\x89PNG" + bytes(3000)).decode()
    image = ImageBlock(source=Base64Source(media_type="image/png", data=data))
    path = tmp_path / "run.jsonl"
    loop = AgentLoop(SumUntilPlanner(target=1), LiveExecutor(toy_registry()))
    result = loop.run([Message.user("what is this?", image)], trace_path=path)
    assert data not in path.read_text()
    assert path.stat().st_size < 4000
    first_message = next(e for e in read_trace(path).events if isinstance(e, MessageEvent))
    elided = first_message.content[1]
    assert isinstance(elided, ImageBlock) and elided.source.type == "elided"
    # The conversation itself (what the planner saw) kept the data.
    assert result.messages[0].content[1] == image


def test_every_line_satisfies_the_committed_schema(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    recorded_run(path)
    schema = json.loads(SCHEMA_PATH.read_text())
    validator = jsonschema.Draft202012Validator(schema)
    for line in path.read_text().splitlines():
        validator.validate(json.loads(line))
    with pytest.raises(jsonschema.ValidationError):
        validator.validate({"kind": "run_end", "seq": 0, "t": 0.0})


def test_schema_file_is_current() -> None:
    repo_root = Path(__file__).resolve().parents[2]
    assert repo_root / "traces" / "trace_event.schema.json" == SCHEMA_PATH
    assert SCHEMA_PATH.read_text() == render_schema(), "run: python -m agentkit.trace_schema"
    assert schema_main(["--check"]) == 0


def test_schema_check_flags_a_stale_file(tmp_path: Path) -> None:
    stale = tmp_path / "schema.json"
    stale.write_text("{}\n")
    assert schema_main(["--check", "--path", str(stale)]) == 1
    assert schema_main(["--path", str(stale)]) == 0
    assert schema_main(["--check", "--path", str(stale)]) == 0
    assert stale.read_text().endswith("}\n")


def test_canonical_events_strip_timing_and_identity(tmp_path: Path) -> None:
    result = recorded_run(tmp_path / "run.jsonl")
    canonical = canonical_events(result.events)
    assert all("t" not in e and "duration_s" not in e for e in canonical)
    assert "run_id" not in canonical[0] and "latency" not in canonical[-1]
    assert isinstance(result.events[0], RunStart) and canonical[0]["seed"] == 3
