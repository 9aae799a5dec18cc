"""Typed tools: a name, a description, pydantic input/output models, and a registry.

The JSON Schema of a tool is generated from its input model, never written by hand; incoming calls
are validated against that schema with jsonschema before the tool runs, so a bad call becomes an
error result that names the field, not a traceback.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, TypeVar

import jsonschema
from pydantic import BaseModel, ValidationError

from agentkit.errors import ToolInputError, ToolOutputError, UnknownToolError

TOOL_NAME_PATTERN = re.compile(r"^[a-zA-Z0-9_-]{1,64}$")

InputT = TypeVar("InputT", bound=BaseModel)
OutputT = TypeVar("OutputT", bound=BaseModel)


@dataclass
class ToolContext:
    """Per-run state handed to every tool call.

    ``seed`` is the run's seed (tools derive their own RNG from it); ``cache`` holds run-scoped
    intermediate results that a later tool reuses instead of recomputing (kept out of traces);
    ``call_id`` is the id of the call being served.
    """

    seed: int = 0
    cache: dict[str, Any] = field(default_factory=dict)
    call_id: str = ""


def _field_path(error: jsonschema.ValidationError) -> str:
    parts = [str(p) for p in error.absolute_path]
    return ".".join(parts) if parts else "(root)"


class Tool(ABC, Generic[InputT, OutputT]):
    """A typed tool. Subclasses set ``input_model``/``output_model`` and implement :meth:`run`.

    ``name`` and ``description`` are instance attributes so one class can serve several
    configured tools (e.g. one estimator at two resolutions).
    """

    input_model: ClassVar[type[BaseModel]]
    output_model: ClassVar[type[BaseModel]]

    def __init__(self, name: str, description: str) -> None:
        if not TOOL_NAME_PATTERN.match(name):
            raise ValueError(f"tool name {name!r} must match {TOOL_NAME_PATTERN.pattern}")
        if not description.strip():
            raise ValueError(f"tool {name!r} needs a description")
        self.name = name
        self.description = description
        self._schema: dict[str, Any] | None = None
        self._validator: jsonschema.protocols.Validator | None = None

    @abstractmethod
    def run(self, args: InputT, ctx: ToolContext) -> OutputT:
        """Do the work. Expected failures are values in the output model; raising means misuse
        or a bug, and the loop turns it into an error result."""

    @property
    def input_schema(self) -> dict[str, Any]:
        if self._schema is None:
            self._schema = self.input_model.model_json_schema()
        return self._schema

    def output_schema(self) -> dict[str, Any]:
        return self.output_model.model_json_schema()

    def spec(self) -> dict[str, Any]:
        """The Anthropic ``tools=[...]`` entry: name, description, input_schema."""
        return {
            "name": self.name,
            "description": self.description,
            "input_schema": self.input_schema,
        }

    def parse_input(self, raw: Any) -> BaseModel:
        """Validate a raw JSON-like input against the schema, then build the input model."""
        if self._validator is None:
            cls = jsonschema.validators.validator_for(self.input_schema)
            self._validator = cls(self.input_schema)
        errors = sorted(self._validator.iter_errors(raw), key=lambda e: list(e.absolute_path))
        if errors:
            first = errors[0]
            raise ToolInputError(
                f"invalid input for tool '{self.name}': field '{_field_path(first)}': "
                f"{first.message}",
                tool=self.name,
                errors=[{"field": _field_path(e), "message": e.message} for e in errors[:10]],
            )
        try:
            return self.input_model.model_validate(raw)
        except ValidationError as e:
            first_error = e.errors()[0]
            location = ".".join(str(p) for p in first_error["loc"]) or "(root)"
            raise ToolInputError(
                f"invalid input for tool '{self.name}': field '{location}': {first_error['msg']}",
                tool=self.name,
                errors=[
                    {"field": ".".join(str(p) for p in err["loc"]), "message": err["msg"]}
                    for err in e.errors()[:10]
                ],
            ) from e

    def check_output(self, output: Any) -> BaseModel:
        if not isinstance(output, self.output_model):
            raise ToolOutputError(
                f"tool '{self.name}' returned {type(output).__name__}, "
                f"expected {self.output_model.__name__}",
                tool=self.name,
            )
        return output


class ToolRegistry:
    """Tools keyed by name; the single list that CLIs, prompts and schema exports read."""

    def __init__(self, tools: Iterable[Tool[Any, Any]] = ()) -> None:
        self._tools: dict[str, Tool[Any, Any]] = {}
        for tool in tools:
            self.register(tool)

    def register(self, tool: Tool[Any, Any]) -> None:
        if tool.name in self._tools:
            raise ValueError(f"a tool named '{tool.name}' is already registered")
        self._tools[tool.name] = tool

    def get(self, name: str) -> Tool[Any, Any]:
        try:
            return self._tools[name]
        except KeyError:
            known = ", ".join(sorted(self._tools)) or "none"
            raise UnknownToolError(f"unknown tool '{name}' (known: {known})", tool=name) from None

    def __contains__(self, name: object) -> bool:
        return name in self._tools

    def __iter__(self) -> Iterator[Tool[Any, Any]]:
        return iter(self._tools.values())

    def __len__(self) -> int:
        return len(self._tools)

    @property
    def names(self) -> list[str]:
        return list(self._tools)

    def specs(self) -> list[dict[str, Any]]:
        """Every tool in the Anthropic ``tools=[{name, description, input_schema}]`` form."""
        return [tool.spec() for tool in self._tools.values()]
