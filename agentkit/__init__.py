"""agentkit: a generic typed-tool message loop with structured traces, audit and replay.

It knows nothing about any application: tools, planners and their payloads are the caller's.
"""

from agentkit.errors import (
    AgentKitError,
    LimitExceededError,
    PlannerOutputError,
    ReplayMismatchError,
    ToolExecutionError,
    ToolInputError,
    ToolOutputError,
    ToolTimeoutError,
    TraceFormatError,
    UnknownToolError,
)
from agentkit.executor import LiveExecutor, ToolExecutor, ToolOutcome
from agentkit.loop import AgentLoop, LoopLimits, RunResult
from agentkit.messages import (
    Block,
    ImageBlock,
    Message,
    TextBlock,
    ToolResultBlock,
    ToolUseBlock,
    to_anthropic,
)
from agentkit.planner import Decision, Planner, PlannerReply, ScriptedPlanner
from agentkit.replay import ReplayExecutor, ReplayReport, replay
from agentkit.tool import Tool, ToolContext, ToolRegistry
from agentkit.trace import TraceWriter, canonical_events, read_trace

__all__ = [
    "AgentKitError",
    "AgentLoop",
    "Block",
    "Decision",
    "ImageBlock",
    "LimitExceededError",
    "LiveExecutor",
    "LoopLimits",
    "Message",
    "Planner",
    "PlannerOutputError",
    "PlannerReply",
    "ReplayExecutor",
    "ReplayMismatchError",
    "ReplayReport",
    "RunResult",
    "ScriptedPlanner",
    "TextBlock",
    "Tool",
    "ToolContext",
    "ToolExecutionError",
    "ToolExecutor",
    "ToolInputError",
    "ToolOutcome",
    "ToolOutputError",
    "ToolRegistry",
    "ToolResultBlock",
    "ToolTimeoutError",
    "ToolUseBlock",
    "TraceFormatError",
    "TraceWriter",
    "UnknownToolError",
    "canonical_events",
    "read_trace",
    "replay",
    "to_anthropic",
]
