"""Tools and the registry: Anthropic-form specs, name checks, input errors that name the field."""

from __future__ import annotations

import pytest
from agentkit_toys import AddTool, EchoTool, toy_registry

from agentkit.errors import ToolInputError, UnknownToolError
from agentkit.tool import ToolRegistry


def test_registry_exports_anthropic_specs() -> None:
    specs = ToolRegistry([AddTool("add", "Add two integers.")]).specs()
    assert specs == [
        {
            "name": "add",
            "description": "Add two integers.",
            "input_schema": {
                "type": "object",
                "title": "AddInput",
                "properties": {
                    "a": {"type": "integer", "title": "A", "description": "first addend"},
                    "b": {"type": "integer", "title": "B", "description": "second addend"},
                },
                "required": ["a", "b"],
            },
        }
    ]


@pytest.mark.parametrize("name", ["", "has space", "dot.ted", "x" * 65, "ünï"])
def test_invalid_tool_names_are_rejected(name: str) -> None:
    with pytest.raises(ValueError, match="must match"):
        AddTool(name, "Add.")


def test_duplicate_and_unknown_names() -> None:
    registry = toy_registry()
    with pytest.raises(ValueError, match="already registered"):
        registry.register(EchoTool("echo", "Again."))
    with pytest.raises(UnknownToolError, match=r"unknown tool 'ad' \(known: add, boom, echo"):
        registry.get("ad")


@pytest.mark.parametrize(
    ("raw", "field", "problem"),
    [
        ({"a": "1", "b": 2}, "a", "is not of type 'integer'"),
        ({"a": 1}, "(root)", "'b' is a required property"),
    ],
)
def test_parse_input_names_the_field(raw: dict[str, object], field: str, problem: str) -> None:
    with pytest.raises(ToolInputError) as info:
        AddTool("add", "Add.").parse_input(raw)
    assert f"field '{field}'" in info.value.message
    assert problem in info.value.message
