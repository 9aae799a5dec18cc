"""FAKE transport for tests: replays scripted responses; it never opens a socket.

Nothing here is a real model response: every response this module builds is written by hand,
named ``FAKE`` (its ``id`` starts with ``msg_FAKE_`` and its ``model`` is the configured one
with ``-FAKE`` appended), and exists only so tests can drive the VLM baselines end to end.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeAlias

from agents.vlm.client import ErrorKind, TransportError

FakeStep: TypeAlias = (
    "dict[str, Any] | TransportError | Callable[[Mapping[str, Any]], dict[str, Any]]"
)


def fake_text(
    text: str, *, stop_reason: str = "end_turn", tokens: tuple[int, int] = (1000, 50)
) -> dict[str, Any]:
    """A FAKE response holding one text block."""
    return _fake([{"type": "text", "text": text}], stop_reason, tokens)


def fake_tool_use(
    code: str, call_id: str, *, text: str = "", tokens: tuple[int, int] = (1500, 200)
) -> dict[str, Any]:
    """A FAKE response that calls ``run_python`` with ``code`` (tool-use id ``call_id``)."""
    content: list[dict[str, Any]] = [{"type": "text", "text": text}] if text else []
    content.append(
        {"type": "tool_use", "id": call_id, "name": "run_python", "input": {"code": code}}
    )
    return _fake(content, "tool_use", tokens)


def fake_refusal(tokens: tuple[int, int] = (1000, 5)) -> dict[str, Any]:
    """A FAKE refusal (``stop_reason="refusal"``, no usable text)."""
    return _fake([{"type": "text", "text": "I can't help with that."}], "refusal", tokens)


def _fake(
    content: list[dict[str, Any]], stop_reason: str, tokens: tuple[int, int]
) -> dict[str, Any]:
    return {
        "id": "msg_FAKE_",
        "type": "message",
        "role": "assistant",
        "model": None,  # filled in by FakeTransport with the requested model + "-FAKE"
        "content": content,
        "stop_reason": stop_reason,
        "usage": {"input_tokens": tokens[0], "output_tokens": tokens[1]},
    }


class FakeTransport:
    """Answers call ``k`` with ``steps[k]``: a response dict, a TransportError to raise (a 429,
    a time-out), or a function of the request. Keeps every request in ``requests``.

    Running past the end of the script raises AssertionError: a test that makes more calls than
    it scripted is wrong, and must not fall through to the network.
    """

    name = "FAKE"

    def __init__(self, steps: Iterable[FakeStep]) -> None:
        self.steps = list(steps)
        self.requests: list[Mapping[str, Any]] = []
        self.timeouts: list[float] = []

    def create(self, request: Mapping[str, Any], timeout_s: float) -> dict[str, Any]:
        index = len(self.requests)
        self.requests.append(request)
        self.timeouts.append(timeout_s)
        if index >= len(self.steps):
            raise AssertionError(
                f"FakeTransport has {len(self.steps)} scripted steps, got call {index + 1}"
            )
        step = self.steps[index]
        if isinstance(step, TransportError):
            raise step
        response = dict(step(request) if callable(step) else step)
        response["id"] = f"msg_FAKE_{index + 1}"
        response["model"] = f"{request['model']}-FAKE"
        return response

    @property
    def calls(self) -> int:
        return len(self.requests)


def rate_limited(retry_after: float | None = 0.5) -> TransportError:
    """A FAKE HTTP 429."""
    return TransportError(
        "rate_limit", "HTTP 429: FAKE rate limit", status=429, retry_after=retry_after
    )


def timed_out(timeout_s: float = 60.0) -> TransportError:
    """A FAKE per-call time-out."""
    return TransportError("timeout", f"FAKE: request timed out after {timeout_s:g} s")


def server_error(status: int = 500) -> TransportError:
    """A FAKE 5xx."""
    kind: ErrorKind = "overloaded" if status == 529 else "server"
    return TransportError(kind, f"HTTP {status}: FAKE server error", status=status)
