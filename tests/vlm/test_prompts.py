"""Prompt templates: strict rendering, and content generated from the registries."""

from __future__ import annotations

import jinja2
import pytest

from policies.vlm_ranker import system_prompt
from prompts import render, template_names
from tools.profilers.schema import FEATURES, GROUPS


def test_a_missing_variable_is_an_error() -> None:
    with pytest.raises(jinja2.UndefinedError):
        render("vlm_ranker_repair.j2", problem="x")  # candidate_names missing


def test_every_template_is_shipped() -> None:
    assert {
        "vlm_ranker_system.j2",
        "vlm_ranker_user.j2",
        "vlm_ranker_repair.j2",
        "vlm_coder_system.j2",
        "vlm_coder_user.j2",
        "vlm_coder_last_turn.j2",
    } <= set(template_names())


def test_the_ranker_prompt_explains_every_candidate_and_feature_group() -> None:
    from tools.estimators.registry import create_estimator

    text = system_prompt(["sift", "orb_teblid", "akaze"])
    for name in ("sift", "orb_teblid", "akaze"):
        assert f"`{name}`" in text and create_estimator(name).description in text
    for group in GROUPS:
        assert f"### {group}" in text
    assert all(f"`{spec.name}`" in text for spec in FEATURES)
