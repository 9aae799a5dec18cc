"""Prompt templates (``*.j2``) and the one strict environment that renders them.

Rendering is strict: a variable the template uses but the caller did not pass raises
:class:`jinja2.UndefinedError` (``StrictUndefined``), so a renamed field cannot silently become
an empty string in a prompt. Output is plain text (no HTML autoescaping).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jinja2

PROMPTS_DIR = Path(__file__).resolve().parent

ENVIRONMENT = jinja2.Environment(
    loader=jinja2.FileSystemLoader(PROMPTS_DIR),
    undefined=jinja2.StrictUndefined,
    autoescape=False,  # prompts are text for a model, not HTML
    keep_trailing_newline=True,
    trim_blocks=True,
    lstrip_blocks=True,
)


def render(name: str, **variables: Any) -> str:
    """Render ``prompts/<name>`` (e.g. ``"vlm_ranker_system.j2"``) with ``variables``."""
    return ENVIRONMENT.get_template(name).render(**variables)


def template_names() -> list[str]:
    """Every template shipped in this package."""
    return sorted(p.name for p in PROMPTS_DIR.glob("*.j2"))
