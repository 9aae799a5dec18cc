"""Anthropic-style messages: a discriminated union (on ``type``) of frozen content blocks.

The loop, the planners and the traces all speak these models. They are a superset of what the
Anthropic Messages API accepts, for two reasons:

- ``ToolResultBlock.output`` carries the tool's output model dumped as JSON, so deterministic
  planners (rankers, policies) read structured data instead of re-parsing text;
- ``PathSource`` lets an image be referenced by file (small traces, replayable), and
  ``ElidedSource`` is what a base64 image becomes inside a trace (a hash and a size, no data).

:func:`to_anthropic` turns blocks and messages into the exact dicts the API accepts.
"""

from __future__ import annotations

import base64
import hashlib
import json
import mimetypes
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeAlias

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

# The image types the Anthropic API accepts.
ImageMediaType: TypeAlias = Literal["image/jpeg", "image/png", "image/gif", "image/webp"]
_MEDIA_TYPES: tuple[str, ...] = ("image/jpeg", "image/png", "image/gif", "image/webp")


class _Frozen(BaseModel):
    # extra="forbid": a typo in a hand-built block or a foreign field in a trace is an error,
    # not silently dropped data.
    model_config = ConfigDict(
        frozen=True, extra="forbid", json_schema_serialization_defaults_required=True
    )


class Base64Source(_Frozen):
    """Image bytes inline, base64-encoded (what the API receives)."""

    type: Literal["base64"] = "base64"
    media_type: ImageMediaType
    data: str


class PathSource(_Frozen):
    """Image referenced by a local file path; read and base64-encoded only when sent to the API."""

    type: Literal["path"] = "path"
    path: str
    media_type: ImageMediaType


class ElidedSource(_Frozen):
    """What a :class:`Base64Source` becomes inside a trace: the data is gone, its identity stays.

    ``sha256`` is the hex digest of the decoded image bytes (the same as the image file's hash),
    ``size_bytes`` their length. It cannot be sent to the API.
    """

    type: Literal["elided"] = "elided"
    media_type: ImageMediaType
    sha256: str
    size_bytes: int


ImageSource: TypeAlias = Annotated[
    Base64Source | PathSource | ElidedSource, Field(discriminator="type")
]


class TextBlock(_Frozen):
    """Plain text from the user or the assistant."""

    type: Literal["text"] = "text"
    text: str


class ImageBlock(_Frozen):
    """An image, inline (base64), by path, or elided (in traces)."""

    type: Literal["image"] = "image"
    source: ImageSource

    @classmethod
    def from_path(cls, path: str | Path, media_type: str | None = None) -> ImageBlock:
        """Reference an image file; the media type is guessed from the suffix when not given."""
        media_type = media_type or mimetypes.guess_type(str(path))[0]
        if media_type not in _MEDIA_TYPES:
            known = ", ".join(_MEDIA_TYPES)
            raise ValueError(f"image {str(path)!r} has media type {media_type!r} (known: {known})")
        return cls(source=PathSource(path=str(path), media_type=media_type))


class ToolUseBlock(_Frozen):
    """The assistant asks for one tool call. ``id`` is unique within a run and deterministic."""

    type: Literal["tool_use"] = "tool_use"
    id: str
    name: str
    input: dict[str, Any]


ToolResultContentBlock: TypeAlias = Annotated[TextBlock | ImageBlock, Field(discriminator="type")]


class ToolResultBlock(_Frozen):
    """The answer to one :class:`ToolUseBlock`, sent back in a user message.

    ``output`` is the tool's output model dumped as JSON (``None`` on error): deterministic planners
    read it directly. ``content`` is what a language model reads; when empty, :func:`to_anthropic`
    fills it with the JSON of ``output``. On error, ``is_error`` is true and ``content`` holds the
    error message.
    """

    type: Literal["tool_result"] = "tool_result"
    tool_use_id: str
    content: str | list[ToolResultContentBlock] = ""
    is_error: bool = False
    output: dict[str, Any] | None = None


Block: TypeAlias = Annotated[
    TextBlock | ImageBlock | ToolUseBlock | ToolResultBlock, Field(discriminator="type")
]
BLOCK_ADAPTER: TypeAdapter[Block] = TypeAdapter(Block)
"""The one adapter that parses any content block from a dict or JSON."""

Role: TypeAlias = Literal["user", "assistant"]


class Message(_Frozen):
    """One turn of the conversation."""

    role: Role
    content: list[Block]

    @classmethod
    def user(cls, *content: Block | str) -> Message:
        """A user message; plain strings become :class:`TextBlock`."""
        return cls(role="user", content=[_as_block(c) for c in content])

    @classmethod
    def assistant(cls, *content: Block | str) -> Message:
        """An assistant message; plain strings become :class:`TextBlock`."""
        return cls(role="assistant", content=[_as_block(c) for c in content])

    def tool_uses(self) -> list[ToolUseBlock]:
        return [b for b in self.content if isinstance(b, ToolUseBlock)]

    def tool_results(self) -> list[ToolResultBlock]:
        return [b for b in self.content if isinstance(b, ToolResultBlock)]


def _as_block(content: Block | str) -> Block:
    return TextBlock(text=content) if isinstance(content, str) else content


# ---- reading a conversation (what planners do) ----------------------------------------------


def step_index(messages: Sequence[Message]) -> int:
    """How many planner turns (assistant messages) the conversation holds so far."""
    return sum(1 for m in messages if m.role == "assistant")


def last_tool_results(messages: Sequence[Message]) -> list[ToolResultBlock]:
    """The tool results of the latest user message, or [] if the last message holds none."""
    if not messages or messages[-1].role != "user":
        return []
    return messages[-1].tool_results()


def all_tool_results(messages: Sequence[Message]) -> list[tuple[ToolUseBlock, ToolResultBlock]]:
    """Every (call, result) pair of the conversation, in order; unanswered calls are skipped."""
    calls: dict[str, ToolUseBlock] = {}
    pairs: list[tuple[ToolUseBlock, ToolResultBlock]] = []
    for message in messages:
        for block in message.content:
            if isinstance(block, ToolUseBlock):
                calls[block.id] = block
            elif isinstance(block, ToolResultBlock) and block.tool_use_id in calls:
                pairs.append((calls[block.tool_use_id], block))
    return pairs


# ---- traces: base64 data out ------------------------------------------------------------------


def elide_images(block: Block) -> Block:
    """Replace base64 image data by its sha256 and size so traces stay small (paths are kept)."""
    if isinstance(block, ImageBlock):
        return _elide_image(block)
    if isinstance(block, ToolResultBlock) and isinstance(block.content, list):
        if not any(isinstance(b, ImageBlock) for b in block.content):
            return block
        content: list[TextBlock | ImageBlock] = [
            _elide_image(b) if isinstance(b, ImageBlock) else b for b in block.content
        ]
        return block.model_copy(update={"content": content})
    return block


def _elide_image(block: ImageBlock) -> ImageBlock:
    source = block.source
    if not isinstance(source, Base64Source):
        return block
    raw = base64.b64decode(source.data)
    elided = ElidedSource(
        media_type=source.media_type, sha256=hashlib.sha256(raw).hexdigest(), size_bytes=len(raw)
    )
    return ImageBlock(source=elided)


def elide_message(message: Message) -> Message:
    """:func:`elide_images` over a whole message (returns the same object when nothing changes)."""
    content = [elide_images(b) for b in message.content]
    if all(new is old for new, old in zip(content, message.content, strict=True)):
        return message
    return Message(role=message.role, content=content)


# ---- the exact dicts the Anthropic Messages API accepts -------------------------------------


def to_anthropic(item: Message | Block | Sequence[Message]) -> Any:
    """Convert a message, a block, or a list of messages to Anthropic Messages API dicts.

    Drops ``output`` (serialising it into the content text when the content is empty), turns
    :class:`PathSource` into base64 by reading the file, and refuses elided images (their data is
    gone: replay a VLM planner from traces whose images are referenced by path).
    """
    if isinstance(item, Message):
        return {"role": item.role, "content": [_block_to_anthropic(b) for b in item.content]}
    if isinstance(item, BaseModel):
        return _block_to_anthropic(item)
    return [to_anthropic(m) for m in item]


def _block_to_anthropic(block: Block) -> dict[str, Any]:
    if isinstance(block, TextBlock):
        return {"type": "text", "text": block.text}
    if isinstance(block, ImageBlock):
        return {"type": "image", "source": _source_to_anthropic(block.source)}
    if isinstance(block, ToolUseBlock):
        return {"type": "tool_use", "id": block.id, "name": block.name, "input": block.input}
    content: str | list[dict[str, Any]]
    if isinstance(block.content, list) and block.content:
        content = [_block_to_anthropic(b) for b in block.content]
    elif isinstance(block.content, str) and block.content:
        content = block.content
    else:
        content = "" if block.output is None else json.dumps(block.output, sort_keys=True)
    return {
        "type": "tool_result",
        "tool_use_id": block.tool_use_id,
        "content": content,
        "is_error": block.is_error,
    }


def _source_to_anthropic(source: Base64Source | PathSource | ElidedSource) -> dict[str, str]:
    if isinstance(source, Base64Source):
        return {"type": "base64", "media_type": source.media_type, "data": source.data}
    if isinstance(source, PathSource):
        data = base64.b64encode(Path(source.path).read_bytes()).decode("ascii")
        return {"type": "base64", "media_type": source.media_type, "data": data}
    raise ValueError(
        f"image sha256={source.sha256} was elided from the trace and cannot be sent to the API"
    )


def from_anthropic_content(blocks: Sequence[Any]) -> list[Block]:
    """Parse the ``content`` of an Anthropic API response (dicts or SDK objects) into blocks.

    Only the fields the runtime knows are kept (the SDK adds e.g. ``citations``); block types other
    than text and tool_use (e.g. ``thinking``) are dropped.
    """
    parsed: list[Block] = []
    for raw in blocks:
        data = raw if isinstance(raw, dict) else raw.model_dump()
        if data.get("type") == "text":
            parsed.append(TextBlock(text=data["text"]))
        elif data.get("type") == "tool_use":
            parsed.append(ToolUseBlock(id=data["id"], name=data["name"], input=data["input"]))
    return parsed
