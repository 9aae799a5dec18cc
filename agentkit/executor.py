"""Executors turn one tool call into one outcome; failures are values, never exceptions.

:class:`LiveExecutor` runs real tools from a :class:`~agentkit.tool.ToolRegistry`;
:class:`agentkit.replay.ReplayExecutor` answers from a recorded trace. The loop only sees the
:class:`ToolExecutor` protocol.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeoutError
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from pydantic import BaseModel

from agentkit.errors import AgentKitError, ToolExecutionError, ToolTimeoutError
from agentkit.logging import get_logger
from agentkit.messages import ToolUseBlock
from agentkit.tool import Tool, ToolContext, ToolRegistry

_log = get_logger(__name__)

Clock = Callable[[], float]


@dataclass(frozen=True, slots=True)
class ToolOutcome:
    """The result of one call: ``output`` (the output model as JSON) XOR ``error``.

    ``error`` is an :meth:`AgentKitError.to_record` dict (``kind``, ``message``, ``details``);
    ``duration_s`` is the wall time of validation + run + output check.
    """

    output: dict[str, Any] | None
    error: dict[str, Any] | None
    duration_s: float

    @property
    def is_error(self) -> bool:
        return self.error is not None


@runtime_checkable
class ToolExecutor(Protocol):
    """Runs tool calls. ``tool_names`` is what the run_start event lists as available."""

    @property
    def tool_names(self) -> list[str]: ...

    def execute(self, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome: ...


@runtime_checkable
class ObservingExecutor(Protocol):
    """An executor that wants to see calls answered by someone else in the same run.

    A replay answers recorded calls itself and hands only the others to its fallback executor.
    A stateful tool behind that fallback (one that remembers earlier calls in ``ctx``) would then
    miss the recorded history; ``observe`` gives it each recorded call and its outcome first.
    """

    def observe(self, call: ToolUseBlock, outcome: ToolOutcome, ctx: ToolContext) -> None: ...


class _DaemonWorkers:
    """A reusable set of daemon worker threads for tool calls that have a time limit.

    Why not ``ThreadPoolExecutor``: a timed-out call cannot be killed (Python has no safe way to
    stop a thread), so its worker stays busy until the tool returns on its own. A fixed-size pool
    would fill up with such strays and queue later calls behind them (their queue time then counts
    against their limit), and its non-daemon workers would keep the interpreter from exiting while
    a stray hangs. Here an idle worker is reused when there is one, otherwise a new daemon thread
    starts; a stray rejoins the idle set when its tool finally returns.
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._lock = threading.Lock()
        self._idle: list[_Worker] = []
        self._started = 0

    def submit(self, fn: Callable[[], Any]) -> Future[Any]:
        future: Future[Any] = Future()
        with self._lock:
            if self._idle:
                worker = self._idle.pop()
            else:
                self._started += 1
                worker = _Worker(f"{self._name}-{self._started}", self._release)
        worker.give(fn, future)
        return future

    def _release(self, worker: _Worker) -> None:
        with self._lock:
            self._idle.append(worker)

    @property
    def threads_started(self) -> int:
        return self._started


class _Worker:
    def __init__(self, name: str, release: Callable[[_Worker], None]) -> None:
        self._release = release
        self._job: tuple[Callable[[], Any], Future[Any]] | None = None
        self._ready = threading.Condition()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def give(self, fn: Callable[[], Any], future: Future[Any]) -> None:
        with self._ready:
            self._job = (fn, future)
            self._ready.notify()

    def _loop(self) -> None:
        while True:
            with self._ready:
                while self._job is None:
                    self._ready.wait()
                fn, future = self._job
                self._job = None
            if not future.set_running_or_notify_cancel():
                self._release(self)
                continue
            try:
                result, error = fn(), None
            except BaseException as e:  # handed to the caller, who decides what it means
                result, error = None, e
            # Back in the idle set before the caller wakes up, so its next call reuses this
            # thread instead of racing it and starting another.
            self._release(self)
            if error is None:
                future.set_result(result)
            else:
                future.set_exception(error)


class LiveExecutor:
    """Runs calls against the tools of a registry, turning every failure into an error outcome.

    ``time_limit_s`` applies to every tool unless ``per_tool_limits[name]`` overrides it (``None``
    there means no limit for that tool). With no limit a tool runs inline in the caller's thread,
    which is the fast path. With a limit it runs in a reusable daemon worker thread; on overrun the
    call gets a :class:`ToolTimeoutError` outcome and the loop goes on, **but the thread keeps
    running until the tool returns by itself** (threads cannot be killed): its result is discarded,
    and it may still touch ``ctx.cache``. Tools that can run long should check a deadline; anything
    that must be killable belongs in a subprocess tool.
    """

    def __init__(
        self,
        registry: ToolRegistry,
        time_limit_s: float | None = None,
        per_tool_limits: Mapping[str, float | None] | None = None,
        clock: Clock = time.perf_counter,
    ) -> None:
        limits = dict(per_tool_limits or {})
        unknown = sorted(set(limits) - set(registry.names))
        if unknown:
            raise ValueError(
                f"time limits for unknown tools {unknown} (known: {', '.join(registry.names)})"
            )
        for name, limit in [("time_limit_s", time_limit_s), *limits.items()]:
            if limit is not None and limit <= 0:
                raise ValueError(f"time limit for {name} must be > 0 s, got {limit}")
        self.registry = registry
        self.time_limit_s = time_limit_s
        self.per_tool_limits = limits
        self._clock = clock
        self._workers = _DaemonWorkers("agentkit-tool")

    @property
    def tool_names(self) -> list[str]:
        return self.registry.names

    def limit_for(self, name: str) -> float | None:
        """The time limit that applies to tool ``name`` (``None``: unlimited, runs inline)."""
        if name in self.per_tool_limits:
            return self.per_tool_limits[name]
        return self.time_limit_s

    def execute(self, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
        start = self._clock()
        try:
            tool = self.registry.get(call.name)
            args = tool.parse_input(call.input)
            limit = self.limit_for(call.name)
            raw = (
                self._run_inline(tool, args, ctx)
                if limit is None
                else self._run_limited(tool, args, ctx, limit)
            )
            output = tool.check_output(raw).model_dump(mode="json")
        except AgentKitError as e:
            return ToolOutcome(None, e.to_record(), self._clock() - start)
        return ToolOutcome(output, None, self._clock() - start)

    def _run_inline(self, tool: Tool[Any, Any], args: BaseModel, ctx: ToolContext) -> Any:
        try:
            return tool.run(args, ctx)
        except AgentKitError:
            raise  # a tool may raise a typed runtime error itself; keep its kind
        except Exception as e:
            raise _execution_error(tool.name, e) from e

    def _run_limited(
        self, tool: Tool[Any, Any], args: BaseModel, ctx: ToolContext, limit_s: float
    ) -> Any:
        future = self._workers.submit(lambda: self._run_inline(tool, args, ctx))
        try:
            return future.result(timeout=limit_s)
        except FutureTimeoutError:
            _log.warning("tool overran its time limit", tool=tool.name, limit_s=limit_s)
            raise ToolTimeoutError(
                f"tool '{tool.name}' overran its time limit of {limit_s:g} s",
                tool=tool.name,
                limit_s=limit_s,
            ) from None


def _execution_error(name: str, error: Exception) -> ToolExecutionError:
    # The result the planner (maybe a language model) reads names the exception but holds no
    # traceback: stack frames are noise to it and bloat the trace. People get them in the log.
    _log.debug(
        "tool raised",
        tool=name,
        traceback="".join(traceback.format_exception(error)),
    )
    return ToolExecutionError(
        f"tool '{name}' raised {type(error).__name__}: {error}",
        tool=name,
        exception=type(error).__name__,
    )
