"""One small client over ``anthropic.Anthropic`` for the VLM baselines.

- The model name comes from configuration: an explicit value (the CLI's ``--model``), else the
  environment variable :data:`MODEL_ENV`, else :data:`DEFAULT_MODEL`, the ONE place a model name
  is written.
- The API key is read from the environment by :class:`AnthropicTransport` and handed straight to
  the SDK: it is never stored in a config, a record, a trace or a log line.
- Images are sent as base64 JPEG blocks downscaled (OpenCV, area interpolation) so their long
  side is at most ``image_long_side``.
- Rate limits (429), overload (529), server errors (5xx), time-outs and dropped connections are
  retried with exponential backoff, honouring ``retry-after``; each attempt is recorded. Other
  client errors (400, 401, ...) are not retried.
- Every call returns its token usage and an estimated cost from :data:`PRICES_USD_PER_MTOK`
  (the one price table); callers put :meth:`VLMResponse.record` into trace decisions.

The :class:`Transport` protocol is the seam: tests inject :class:`agents.vlm.fake.FakeTransport`,
which replays scripted responses and never opens a socket.
"""

from __future__ import annotations

import base64
import hashlib
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Protocol

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict

from agentkit.messages import Base64Source, Block, ImageBlock, Message, from_anthropic_content
from agentkit.messages import to_anthropic as _to_anthropic

DEFAULT_MODEL = "claude-sonnet-4-5"
"""The default model: the only place a model name is written (override: --model or env)."""

MODEL_ENV = "POSEAGENT_VLM_MODEL"
API_KEY_ENV = "ANTHROPIC_API_KEY"

# USD per million tokens (input, output), matched by longest model-name prefix. Estimates only:
# check the provider's price list before a large run. Unknown models use the most expensive
# row, so an estimate errs high rather than low.
PRICES_USD_PER_MTOK: dict[str, tuple[float, float]] = {
    "claude-opus-4-5": (5.0, 25.0),
    "claude-opus-4": (15.0, 75.0),
    "claude-sonnet-4": (3.0, 15.0),
    "claude-3-7-sonnet": (3.0, 15.0),
    "claude-haiku-4-5": (1.0, 5.0),
    "claude-3-5-haiku": (0.8, 4.0),
}
_FALLBACK_PRICE = max(PRICES_USD_PER_MTOK.values())

# Error kinds worth another attempt; "client" (4xx other than 429) and "auth" are final.
RETRYABLE = frozenset({"rate_limit", "overloaded", "server", "timeout", "connection"})

ErrorKind = Literal["rate_limit", "overloaded", "server", "timeout", "connection", "client", "auth"]


class VLMError(Exception):
    """Base of the client's errors; ``record()`` is JSON for a trace."""

    def __init__(self, message: str, **details: Any) -> None:
        super().__init__(message)
        self.message = message
        self.details = details

    def record(self) -> dict[str, Any]:
        return {"error": type(self).__name__, "message": self.message, **self.details}


class MissingAPIKeyError(VLMError):
    """``ANTHROPIC_API_KEY`` is not set."""


class TransportError(VLMError):
    """One failed attempt, classified: ``kind``, HTTP ``status`` and ``retry_after`` (seconds)."""

    def __init__(
        self,
        kind: ErrorKind,
        message: str,
        status: int | None = None,
        retry_after: float | None = None,
    ) -> None:
        super().__init__(message, kind=kind, status=status, retry_after=retry_after)
        self.kind = kind
        self.status = status
        self.retry_after = retry_after


class VLMCallError(VLMError):
    """A call that failed for good (retries exhausted or a non-retryable error)."""


def resolve_model(explicit: str | None = None) -> str:
    """``explicit`` (the CLI flag), else ``$POSEAGENT_VLM_MODEL``, else :data:`DEFAULT_MODEL`."""
    return explicit or os.environ.get(MODEL_ENV) or DEFAULT_MODEL


def price_for(model: str) -> tuple[float, float]:
    """(input, output) USD per million tokens for ``model`` (longest matching prefix)."""
    matches = [prefix for prefix in PRICES_USD_PER_MTOK if model.startswith(prefix)]
    return PRICES_USD_PER_MTOK[max(matches, key=len)] if matches else _FALLBACK_PRICE


def estimate_cost(model: str, input_tokens: float, output_tokens: float) -> float:
    """Estimated USD for the given token counts."""
    price_in, price_out = price_for(model)
    return (input_tokens * price_in + output_tokens * price_out) / 1e6


def image_tokens(width: int, height: int) -> int:
    """The provider's rule of thumb for the input tokens of an image: width × height / 750."""
    return math.ceil(width * height / 750)


# ---- images ---------------------------------------------------------------------------------


class SentImage(BaseModel):
    """What was sent for one image (recorded instead of the data): size and hash of the JPEG."""

    model_config = ConfigDict(frozen=True)

    path: str
    width: int
    height: int
    original_width: int
    original_height: int
    sha256: str
    size_bytes: int


def downscaled_size(width: int, height: int, long_side: int) -> tuple[int, int]:
    """(w, h) with the long side at most ``long_side``, aspect kept; never upscaled."""
    scale = min(1.0, long_side / max(width, height))
    return max(1, round(width * scale)), max(1, round(height * scale))


def image_block(
    path: str | Path, long_side: int, quality: int = 90
) -> tuple[ImageBlock, SentImage]:
    """A base64 JPEG image block of ``path`` downscaled to ``long_side``, and its record."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise VLMError(f"cannot read image {str(path)!r}", path=str(path))
    height, width = image.shape[:2]
    new_w, new_h = downscaled_size(width, height, long_side)
    if (new_w, new_h) != (width, height):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_AREA)
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise VLMError(f"cannot encode image {str(path)!r} as JPEG", path=str(path))
    raw = np.asarray(encoded).tobytes()
    block = ImageBlock(
        source=Base64Source(media_type="image/jpeg", data=base64.b64encode(raw).decode("ascii"))
    )
    sent = SentImage(
        path=str(path),
        width=new_w,
        height=new_h,
        original_width=width,
        original_height=height,
        sha256=hashlib.sha256(raw).hexdigest(),
        size_bytes=len(raw),
    )
    return block, sent


# ---- transport ------------------------------------------------------------------------------


class Transport(Protocol):
    """Sends one Messages API request; returns the response as a dict or raises TransportError.

    The response dict has ``content`` (API blocks), ``stop_reason``, ``model`` and ``usage``
    (``input_tokens``, ``output_tokens``).
    """

    name: str

    def create(self, request: Mapping[str, Any], timeout_s: float) -> dict[str, Any]: ...


class AnthropicTransport:
    """The real transport: ``anthropic.Anthropic().messages.create`` with SDK retries off
    (this client retries, so every attempt is visible in the trace)."""

    name = "anthropic"

    def __init__(self) -> None:
        key = os.environ.get(API_KEY_ENV)
        if not key:
            raise MissingAPIKeyError(
                f"{API_KEY_ENV} is not set: export your Anthropic API key to run the VLM baselines"
            )
        import anthropic  # deferred: only real runs need the SDK loaded

        self._anthropic = anthropic
        # The key goes straight to the SDK and is not kept on this object.
        self._client = anthropic.Anthropic(api_key=key, max_retries=0)

    def create(self, request: Mapping[str, Any], timeout_s: float) -> dict[str, Any]:
        sdk = self._anthropic
        try:
            response = self._client.messages.create(**request, timeout=timeout_s)
        except sdk.APITimeoutError as e:  # a subclass of APIConnectionError: check it first
            raise TransportError("timeout", f"request timed out after {timeout_s:g} s") from e
        except sdk.APIConnectionError as e:
            raise TransportError("connection", f"connection error: {e}") from e
        except sdk.APIStatusError as e:
            raise _status_error(e.status_code, str(e), e.response.headers.get("retry-after")) from e
        dumped: dict[str, Any] = response.model_dump(mode="json")
        return dumped


def _status_error(status: int, message: str, retry_after: str | None) -> TransportError:
    kind: ErrorKind
    if status == 429:
        kind = "rate_limit"
    elif status == 529:
        kind = "overloaded"
    elif status >= 500:
        kind = "server"
    elif status in (401, 403):
        kind = "auth"
    else:
        kind = "client"
    wait: float | None = None
    if retry_after is not None:
        try:
            wait = float(retry_after)
        except ValueError:
            wait = None  # an HTTP date: fall back to our own backoff
    return TransportError(kind, f"HTTP {status}: {message}", status=status, retry_after=wait)


# ---- the client -----------------------------------------------------------------------------


@dataclass(frozen=True)
class VLMConfig:
    """Call settings. ``timeout_s`` is per attempt; ``max_retries`` counts extra attempts."""

    model: str = field(default_factory=resolve_model)
    max_tokens: int = 1024
    temperature: float = 0.0
    timeout_s: float = 60.0
    max_retries: int = 4
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0
    image_long_side: int = 768

    def record(self) -> dict[str, Any]:
        """JSON for a trace (holds no secret: the key never enters the config)."""
        return {
            "model": self.model,
            "max_tokens": self.max_tokens,
            "temperature": self.temperature,
            "timeout_s": self.timeout_s,
            "max_retries": self.max_retries,
            "image_long_side": self.image_long_side,
        }


@dataclass
class Usage:
    """Token counts and estimated cost (USD), per call or summed over a run."""

    calls: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    cost_usd: float = 0.0

    def add(self, other: Usage) -> None:
        self.calls += other.calls
        self.input_tokens += other.input_tokens
        self.output_tokens += other.output_tokens
        self.cost_usd += other.cost_usd

    def record(self) -> dict[str, Any]:
        return {
            "calls": self.calls,
            "input_tokens": self.input_tokens,
            "output_tokens": self.output_tokens,
            "cost_usd": round(self.cost_usd, 6),
        }


@dataclass(frozen=True)
class VLMResponse:
    """One successful call: parsed blocks, raw text, stop reason, usage, cost and attempts."""

    content: list[Block]
    text: str
    stop_reason: str | None
    model: str
    usage: Usage
    attempts: list[dict[str, Any]]
    duration_s: float

    @property
    def refused(self) -> bool:
        return self.stop_reason == "refusal"

    def record(self) -> dict[str, Any]:
        """JSON for a trace decision: no images, no key; the text is cut at 4000 characters."""
        return {
            "model": self.model,
            "stop_reason": self.stop_reason,
            "usage": self.usage.record(),
            "attempts": self.attempts,
            "duration_s": round(self.duration_s, 3),
            "text": self.text[:4000],
        }


class VLMClient:
    """Calls the Messages API through a :class:`Transport`, with retries and accounting.

    ``sleep`` and ``clock`` are injectable so tests of the backoff take no time. ``usage`` sums
    every successful call made through this client.
    """

    def __init__(
        self,
        config: VLMConfig | None = None,
        transport: Transport | None = None,
        *,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or VLMConfig()
        self.transport: Transport = transport if transport is not None else AnthropicTransport()
        self.sleep = sleep
        self.clock = clock
        self.usage = Usage()

    @classmethod
    def from_env(
        cls,
        model: str | None = None,
        transport: Transport | None = None,
        *,
        sleep: Callable[[float], None] = time.sleep,
        **settings: Any,
    ) -> VLMClient:
        """A client for ``resolve_model(model)`` with ``settings`` (VLMConfig fields); raises
        MissingAPIKeyError without a key (unless a transport is given)."""
        config = replace(VLMConfig(), model=resolve_model(model), **settings)
        return cls(config, transport, sleep=sleep)

    def image(self, path: str | Path) -> tuple[ImageBlock, SentImage]:
        """An image block at this client's ``image_long_side``."""
        return image_block(path, self.config.image_long_side)

    def complete(
        self,
        *,
        system: str,
        messages: Sequence[Message],
        tools: Sequence[Mapping[str, Any]] | None = None,
        tool_choice: Mapping[str, Any] | None = None,
        max_tokens: int | None = None,
    ) -> VLMResponse:
        """One call, retried on transient errors; raises :class:`VLMCallError` when it fails."""
        config = self.config
        request: dict[str, Any] = {
            "model": config.model,
            "max_tokens": max_tokens or config.max_tokens,
            "temperature": config.temperature,
            "system": system,
            "messages": _to_anthropic(list(messages)),
        }
        if tools:
            request["tools"] = [dict(t) for t in tools]
        if tool_choice:
            request["tool_choice"] = dict(tool_choice)
        attempts: list[dict[str, Any]] = []
        started = self.clock()
        for attempt in range(1, config.max_retries + 2):
            try:
                raw = self.transport.create(request, config.timeout_s)
            except TransportError as e:
                record: dict[str, Any] = {"attempt": attempt, **e.record()}
                attempts.append(record)
                if e.kind not in RETRYABLE or attempt > config.max_retries:
                    raise VLMCallError(
                        f"VLM call failed after {attempt} attempt(s): {e.message}",
                        kind=e.kind,
                        attempts=attempts,
                    ) from e
                wait = self._backoff(attempt, e.retry_after)
                record["wait_s"] = wait
                self.sleep(wait)
                continue
            attempts.append({"attempt": attempt, "ok": True})
            return self._response(raw, attempts, self.clock() - started)
        raise AssertionError("unreachable: the loop returns or raises")

    def _backoff(self, attempt: int, retry_after: float | None) -> float:
        config = self.config
        if retry_after is not None and retry_after >= 0:
            # The server knows when capacity returns; waiting less only earns another 429.
            return min(retry_after, config.max_backoff_s)
        return min(config.backoff_s * 2 ** (attempt - 1), config.max_backoff_s)

    def _response(
        self, raw: Mapping[str, Any], attempts: list[dict[str, Any]], duration: float
    ) -> VLMResponse:
        model = str(raw.get("model") or self.config.model)
        usage_raw = raw.get("usage") or {}
        tokens_in = int(usage_raw.get("input_tokens") or 0)
        tokens_out = int(usage_raw.get("output_tokens") or 0)
        # Priced by the configured model: the response may name a dated snapshot of it.
        usage = Usage(
            1, tokens_in, tokens_out, estimate_cost(self.config.model, tokens_in, tokens_out)
        )
        self.usage.add(usage)
        raw_content = list(raw.get("content") or [])
        text = "".join(
            str(b.get("text", ""))
            for b in raw_content
            if isinstance(b, dict) and b.get("type") == "text"
        )
        return VLMResponse(
            content=from_anthropic_content(raw_content),
            text=text,
            stop_reason=raw.get("stop_reason"),
            model=model,
            usage=usage,
            attempts=attempts,
            duration_s=duration,
        )
