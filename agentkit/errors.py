"""One error class per kind of failure, each serialisable into a trace event."""

from __future__ import annotations

from typing import Any


class AgentKitError(Exception):
    """Base of every error the runtime records; ``kind`` names it in traces."""

    kind = "agentkit_error"

    def __init__(self, message: str, **details: Any) -> None:
        super().__init__(message)
        self.message = message
        self.details = details

    def to_record(self) -> dict[str, Any]:
        return {"kind": self.kind, "message": self.message, "details": self.details}


class UnknownToolError(AgentKitError):
    """A call names a tool that is not registered."""

    kind = "unknown_tool"


class ToolInputError(AgentKitError):
    """A call's input does not match the tool's JSON Schema (the message names the field)."""

    kind = "tool_input"


class ToolExecutionError(AgentKitError):
    """The tool raised while running."""

    kind = "tool_execution"


class ToolTimeoutError(AgentKitError):
    """The tool overran its time limit."""

    kind = "tool_timeout"


class ToolOutputError(AgentKitError):
    """The tool returned something that is not its declared output model."""

    kind = "tool_output"


class PlannerOutputError(AgentKitError):
    """The planner's reply could not be understood (bad JSON, unknown names, wrong shape)."""

    kind = "planner_output"


class LimitExceededError(AgentKitError):
    """The loop hit its step or total-time limit."""

    kind = "limit_exceeded"


class ReplayMismatchError(AgentKitError):
    """Strict replay met a tool call that the recorded trace does not hold."""

    kind = "replay_mismatch"


class TraceFormatError(AgentKitError):
    """A trace file does not parse as trace events (the message names the line)."""

    kind = "trace_format"
