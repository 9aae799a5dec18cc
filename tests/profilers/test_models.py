"""The pluggable slot for real scene models: NaN when absent, filled when a model is plugged in."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar

import _profile_scenes as scenes
import numpy as np
import pytest

from agentkit.tool import ToolContext
from agents.profiling_agent import ProfilingAgent
from tools.profilers.images import PairImages, pair_from_arrays
from tools.profilers.models import MODEL_FEATURES, ModelsProfiler, SceneModel


class FakeIndoorClassifier(SceneModel):
    """Stands in for CLIP: 'indoor' when the top of the image is darker than the bottom."""

    name: ClassVar[str] = "fake_clip"
    provides: ClassVar[tuple[str, ...]] = (
        "model_indoor_prob_0",
        "model_indoor_prob_1",
        "model_indoor_prob_mean",
    )

    def __init__(self) -> None:
        self.loaded = False

    def availability(self) -> tuple[bool, str]:
        return True, "in memory"

    def setup(self) -> None:
        self.loaded = True

    def features(self, images: PairImages) -> Mapping[str, float]:
        probabilities = [
            0.9 if view.gray[:100].mean() < view.gray[-100:].mean() else 0.2
            for view in images.views
        ]
        return {
            "model_indoor_prob_0": probabilities[0],
            "model_indoor_prob_1": probabilities[1],
            "model_indoor_prob_mean": float(np.mean(probabilities)),
            "model_sky_ratio_0": 0.5,
        }  # not in ``provides``: must be ignored


class AbsentSegmenter(SceneModel):
    name: ClassVar[str] = "segformer"
    provides: ClassVar[tuple[str, ...]] = ("model_sky_ratio_0",)

    def availability(self) -> tuple[bool, str]:
        return False, "no checkpoint at /weights/segformer.pt"

    def features(self, images: PairImages) -> Mapping[str, float]:
        raise AssertionError("an unavailable model must not run")


class BrokenModel(FakeIndoorClassifier):
    name: ClassVar[str] = "broken"

    def features(self, images: PairImages) -> Mapping[str, float]:
        raise RuntimeError("CUDA out of memory")


def images() -> PairImages:
    return pair_from_arrays(scenes.texture(1), scenes.texture(2), scenes.K, scenes.K)


def test_without_models_every_model_feature_is_nan() -> None:
    output = ModelsProfiler(models=[]).profile(images(), ToolContext())
    assert output.status == "unavailable"
    assert "no scene model installed" in output.message
    assert all(math.isnan(value) for value in output.features().values())
    assert set(output.features()) == set(MODEL_FEATURES)


def test_a_plugged_in_model_fills_only_what_it_provides() -> None:
    model = FakeIndoorClassifier()
    tool = ModelsProfiler(models=[model, AbsentSegmenter()])
    output = tool.profile(images(), ToolContext())
    features = output.features()
    assert model.loaded and output.status == "ok"
    assert features["model_indoor_prob_0"] in (0.2, 0.9)
    assert math.isfinite(features["model_indoor_prob_mean"])
    assert math.isnan(features["model_sky_ratio_0"])
    assert "segformer: no checkpoint" in output.message


def test_a_failing_model_costs_only_its_own_features() -> None:
    tool = ModelsProfiler(models=[BrokenModel()])
    output = tool.profile(images(), ToolContext())
    assert output.status == "ok" and "broken: RuntimeError: CUDA out of memory" in output.message
    assert all(math.isnan(value) for value in output.features().values())


def test_a_model_claiming_unknown_features_is_rejected() -> None:
    class Wrong(FakeIndoorClassifier):
        provides: ClassVar[tuple[str, ...]] = ("clip_indoor",)

    with pytest.raises(ValueError, match=r"provides unknown features \['clip_indoor'\]"):
        ModelsProfiler(models=[Wrong()])


def test_the_agent_carries_plugged_in_features(agent: ProfilingAgent) -> None:
    tools = [
        tool if tool.name != "profile_models" else ModelsProfiler([FakeIndoorClassifier()])
        for tool in agent.tools
    ]
    profile = ProfilingAgent(tools, groups="scene").profile_arrays(
        scenes.texture(1), scenes.texture(2), scenes.K, scenes.K
    )
    assert math.isfinite(profile.features["model_indoor_prob_0"])
    assert profile.status["profile_models"] == "ok"
