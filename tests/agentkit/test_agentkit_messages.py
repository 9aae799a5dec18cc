"""Content blocks: one discriminated union, frozen, and exact Anthropic API dicts."""

from __future__ import annotations

import base64
import hashlib
from pathlib import Path

import pytest
from pydantic import ValidationError

from agentkit.messages import (
    BLOCK_ADAPTER,
    Base64Source,
    ElidedSource,
    ImageBlock,
    Message,
    PathSource,
    TextBlock,
    ToolResultBlock,
    ToolUseBlock,
    all_tool_results,
    elide_message,
    from_anthropic_content,
    last_tool_results,
    to_anthropic,
)

PNG_BYTES = b"\x89PNG\r\n\x1a\n" + bytes(range(64))


def test_block_union_dispatches_on_type() -> None:
    blocks = [
        {"type": "text", "text": "hi"},
        {"type": "image", "source": {"type": "path", "path": "a.png", "media_type": "image/png"}},
        {"type": "tool_use", "id": "call_1_0", "name": "add", "input": {"a": 1}},
        {"type": "tool_result", "tool_use_id": "call_1_0", "content": "", "output": {"sum": 1}},
    ]
    parsed = [BLOCK_ADAPTER.validate_python(b) for b in blocks]
    assert [type(b) for b in parsed] == [TextBlock, ImageBlock, ToolUseBlock, ToolResultBlock]
    with pytest.raises(ValidationError, match="tool_use"):
        BLOCK_ADAPTER.validate_python({"type": "thinking", "thinking": "..."})


def test_blocks_are_frozen_and_strict() -> None:
    block = TextBlock(text="x")
    with pytest.raises(ValidationError):
        block.text = "y"  # type: ignore[misc]
    with pytest.raises(ValidationError, match="extra"):
        TextBlock.model_validate({"type": "text", "text": "x", "colour": "red"})


def test_to_anthropic_tool_result_drops_output_and_serialises_it() -> None:
    result = ToolResultBlock(tool_use_id="call_1_0", output={"sum": 3, "a": [1]})
    assert to_anthropic(result) == {
        "type": "tool_result",
        "tool_use_id": "call_1_0",
        "content": '{"a": [1], "sum": 3}',
        "is_error": False,
    }
    with_text = ToolResultBlock(tool_use_id="c", content="three", output={"sum": 3})
    assert to_anthropic(with_text)["content"] == "three"


def test_to_anthropic_reads_path_images(tmp_path: Path) -> None:
    image = tmp_path / "im.png"
    image.write_bytes(PNG_BYTES)
    message = Message.user("look", ImageBlock.from_path(image))
    assert to_anthropic([message]) == [
        {
            "role": "user",
            "content": [
                {"type": "text", "text": "look"},
                {
                    "type": "image",
                    "source": {
                        "type": "base64",
                        "media_type": "image/png",
                        "data": base64.b64encode(PNG_BYTES).decode(),
                    },
                },
            ],
        }
    ]


def test_image_from_path_rejects_unknown_media_type() -> None:
    with pytest.raises(ValueError, match=r"image/tiff.*known: image/jpeg"):
        ImageBlock.from_path("scan.tiff")


def test_elide_replaces_base64_by_hash_and_size() -> None:
    data = base64.b64encode(PNG_BYTES).decode()
    image = ImageBlock(source=Base64Source(media_type="image/png", data=data))
    nested = ToolResultBlock(tool_use_id="c", content=[TextBlock(text="t"), image])
    elided = elide_message(Message.user("x", image, nested))
    source = elided.content[1].source  # type: ignore[union-attr]
    assert source == ElidedSource(
        media_type="image/png",
        sha256=hashlib.sha256(PNG_BYTES).hexdigest(),
        size_bytes=len(PNG_BYTES),
    )
    assert data not in elided.model_dump_json()
    with pytest.raises(ValueError, match="elided"):
        to_anthropic(elided)
    path_only = Message.user(ImageBlock(source=PathSource(path="a.png", media_type="image/png")))
    assert elide_message(path_only) is path_only


def test_reading_tool_results_from_a_conversation() -> None:
    call = ToolUseBlock(id="call_1_0", name="add", input={"a": 1, "b": 2})
    result = ToolResultBlock(tool_use_id="call_1_0", output={"sum": 3})
    messages = [Message.user("go"), Message.assistant(call), Message(role="user", content=[result])]
    assert last_tool_results(messages) == [result]
    assert last_tool_results(messages[:2]) == []
    assert all_tool_results(messages) == [(call, result)]


def test_from_anthropic_content_keeps_known_fields() -> None:
    blocks = from_anthropic_content(
        [
            {"type": "thinking", "thinking": "hmm", "signature": "s"},
            {"type": "text", "text": "ok", "citations": None},
            {"type": "tool_use", "id": "toolu_1", "name": "add", "input": {"a": 1, "b": 2}},
        ]
    )
    assert blocks == [
        TextBlock(text="ok"),
        ToolUseBlock(id="toolu_1", name="add", input={"a": 1, "b": 2}),
    ]
