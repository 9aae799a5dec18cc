"""Trace events: a discriminated union (on ``kind``) of frozen models, written as JSONL.

A trace is one run: ``run_start``, then the initial messages, then per planner turn its decisions,
the assistant message, a ``tool_call``/``tool_result`` pair per call and the user message holding
the results, and finally ``run_end``. Every event has ``seq`` (0, 1, 2, ... in file order) and ``t``
(seconds since the run started, from the loop's clock). ``step`` is the planner turn an event
belongs to (1-based; 0 for the initial messages).

Files are written append-only and flushed per event (no fsync: a killed process leaves every
event it wrote, a power cut may lose the tail), so a crash leaves a readable prefix:
:func:`read_trace` parses it and says whether the run finished. One :data:`TRACE_EVENT_ADAPTER`
reads every event, and replay goes back through it.
"""

from __future__ import annotations

import functools
import json
import platform
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from types import TracebackType
from typing import IO, Annotated, Any, Literal, TypeAlias

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from agentkit.errors import TraceFormatError
from agentkit.messages import Block, Role

TRACE_VERSION = 1
"""Bumped when an event changes shape; readers can refuse traces they do not know."""


class _Event(BaseModel):
    # Defaults are written out in every line, so the (serialization) schema marks them required.
    model_config = ConfigDict(
        frozen=True, extra="forbid", json_schema_serialization_defaults_required=True
    )

    seq: int = Field(ge=0, description="position of the event in the trace, from 0")
    t: float = Field(description="seconds since the run started (loop clock)")


class RunStart(_Event):
    """What was run, with what, where: enough to re-run or replay it."""

    kind: Literal["run_start"] = "run_start"
    trace_version: int = TRACE_VERSION
    run_id: str
    seed: int
    planner: str = Field(description="the planner's name")
    planner_config: dict[str, Any]
    config: dict[str, Any] = Field(description="the caller's run configuration, verbatim")
    limits: dict[str, Any] = Field(description="the loop limits (max_steps, total_time_s, ...)")
    versions: dict[str, str] = Field(description="python and package versions")
    tools: list[str] = Field(description="names of the tools the executor offered")
    replay_of: str | None = Field(default=None, description="run_id of the replayed trace")


class MessageEvent(_Event):
    """One conversation message, exactly as the planner saw it (base64 images elided)."""

    kind: Literal["message"] = "message"
    step: int
    role: Role
    content: list[Block]


class ToolCallEvent(_Event):
    """A tool call about to run."""

    kind: Literal["tool_call"] = "tool_call"
    step: int
    call_id: str
    name: str
    input: dict[str, Any]


class ToolResultEvent(_Event):
    """The outcome of the call ``call_id``: ``output`` (JSON of the output model) XOR ``error``."""

    kind: Literal["tool_result"] = "tool_result"
    step: int
    call_id: str
    name: str
    output: dict[str, Any] | None
    is_error: bool
    error: dict[str, Any] | None = Field(description="AgentKitError.to_record(): kind, message")
    duration_s: float


class DecisionEvent(_Event):
    """A planner or policy decision with its payload (scores, thresholds) and reason."""

    kind: Literal["decision"] = "decision"
    step: int
    source: Literal["planner", "policy"]
    name: str
    payload: dict[str, Any]
    reason: str


class ErrorEvent(_Event):
    """A run-level error (bad planner output, limit hit, executor failure)."""

    kind: Literal["error"] = "error"
    step: int
    error: dict[str, Any] = Field(description="AgentKitError.to_record(): kind, message, details")


class RunEnd(_Event):
    """How the run ended. ``latency`` sums tool durations per tool name, plus planner and total."""

    kind: Literal["run_end"] = "run_end"
    status: Literal["final", "limit", "error"]
    final: dict[str, Any] | None
    steps: int = Field(description="planner turns taken")
    duration_s: float
    latency: dict[str, float]


TraceEvent: TypeAlias = Annotated[
    RunStart | MessageEvent | ToolCallEvent | ToolResultEvent | DecisionEvent | ErrorEvent | RunEnd,
    Field(discriminator="kind"),
]
TRACE_EVENT_ADAPTER: TypeAdapter[TraceEvent] = TypeAdapter(TraceEvent)
"""The one adapter that reads (and describes, as JSON Schema) every trace event."""

# Fields that differ between two runs of the same inputs and seed (timing and identity); they are
# left out when comparing runs.
TIMING_FIELDS: frozenset[str] = frozenset({"t", "duration_s", "latency"})
IDENTITY_FIELDS: frozenset[str] = frozenset({"run_id", "replay_of"})


class TraceWriter:
    """Append-only JSONL writer: one event per line, flushed after each event.

    The file is created (parents too) and truncated on open: one trace file holds one run.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[str] | None = self.path.open("w", encoding="utf-8")

    def write(self, event: BaseModel) -> None:
        if self._file is None:
            raise ValueError(f"trace {self.path} is closed")
        # model_dump_json runs in pydantic-core: far cheaper than json.dumps(model_dump()).
        self._file.write(event.model_dump_json() + "\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass(frozen=True)
class TraceReadResult:
    """Events parsed from a trace file.

    ``complete``: the last event is ``run_end``. ``truncated_line``: the 1-based number of a partial
    last line that was skipped (the writer was killed mid-line), else ``None``.
    """

    events: list[TraceEvent]
    complete: bool
    truncated_line: int | None


def read_trace(path: str | Path) -> TraceReadResult:
    """Parse a JSONL trace, tolerating a cut in its last line.

    A last line without its newline that does not parse is the trace of a killed process: the
    events before it are returned with ``complete=False``. Any other line that does not parse
    raises :class:`TraceFormatError` naming the line.
    """
    data = Path(path).read_bytes()
    lines = data.split(b"\n")
    # A well-formed file ends with "\n", so the split's last piece is empty; anything else there
    # is a line the writer never finished.
    unterminated = lines.pop()
    events: list[TraceEvent] = []
    for number, line in enumerate(lines, start=1):
        events.append(_parse_line(path, number, line))
    truncated_line: int | None = None
    if unterminated.strip():
        try:
            events.append(TRACE_EVENT_ADAPTER.validate_json(unterminated))
        except ValidationError:
            truncated_line = len(lines) + 1
    complete = bool(events) and isinstance(events[-1], RunEnd)
    return TraceReadResult(events=events, complete=complete, truncated_line=truncated_line)


def _parse_line(path: str | Path, number: int, line: bytes) -> TraceEvent:
    try:
        return TRACE_EVENT_ADAPTER.validate_json(line)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(line)"
        raise TraceFormatError(
            f"{path}: line {number} is not a trace event: {where}: {first['msg']}",
            path=str(path),
            line=number,
        ) from e


def canonical_events(events: Iterable[BaseModel]) -> list[dict[str, Any]]:
    """Events as JSON dicts without timing (``t``, ``duration_s``, ``latency``) or identity
    (``run_id``, ``replay_of``) fields: two runs of the same inputs and seed compare equal."""
    return [_strip(event.model_dump(mode="json")) for event in events]


def _strip(value: dict[str, Any]) -> dict[str, Any]:
    dropped = TIMING_FIELDS | IDENTITY_FIELDS
    return {k: v for k, v in value.items() if k not in dropped}


def collect_versions(packages: Iterable[str] = ()) -> dict[str, str]:
    """``{"python": "3.11.7", package: version, ...}``; a missing package reads "not installed"."""
    versions = {"python": platform.python_version()}
    for package in packages:
        versions[package] = _package_version(package)
    return versions


@functools.cache
def _package_version(package: str) -> str:
    # Every loop records these in its run_start, and reading a package's metadata parses its
    # METADATA file (about 1 ms each): uncached, that was most of the time of a loop replay.
    # What is installed does not change under a running process.
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def events_of_kind(events: Iterable[TraceEvent], kind: str) -> list[TraceEvent]:
    """The events whose ``kind`` is ``kind``, in order."""
    return [e for e in events if e.kind == kind]


def trace_event_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) that every line of a trace file satisfies."""
    # Serialization mode: the schema describes lines as written (every field present).
    schema = TRACE_EVENT_ADAPTER.json_schema(mode="serialization")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "agentkit trace event",
        "description": f"One line of an agentkit JSONL trace (trace_version {TRACE_VERSION}).",
        **schema,
    }


def render_schema() -> str:
    """The schema file's exact text: sorted keys, indent 2, trailing newline."""
    return json.dumps(trace_event_schema(), sort_keys=True, indent=2) + "\n"


def write_schema(path: str | Path) -> Path:
    """Write :func:`render_schema` to ``path`` and return it."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(render_schema(), encoding="utf-8")
    return target


def canonical_json(mapping: Mapping[str, Any]) -> str:
    """Canonical JSON of a mapping (sorted keys, no spaces): the key used to match tool inputs."""
    return json.dumps(mapping, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
