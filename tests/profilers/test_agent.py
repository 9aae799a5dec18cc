"""The profiling agent: one flat profile, images loaded once, failures isolated, cache reused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import _profile_scenes as scenes
import cv2
import numpy as np
import pytest

from agentkit.tool import ToolContext
from agents.profiling_agent import PairProfile, ProfilePairTool, ProfilingAgent
from tools.core.candidate import Correspondences
from tools.core.dataset import load_dataset
from tools.profilers import cache, images
from tools.profilers.base import ProfileResult
from tools.profilers.images import PairImages
from tools.profilers.quality import QualityProfiler
from tools.profilers.registry import PROFILERS, create_profiler
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names, tool_feature_names
from tools.profilers.two_view import rotation_angle_deg
from tools.profilers.xfeat import XFeatProfileConfig, XFeatProfiler


class ExplodingQuality(QualityProfiler):
    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        raise RuntimeError("simulated bug")


def test_profile_has_every_feature_in_schema_order(rotation_profile: PairProfile) -> None:
    assert list(rotation_profile.features) == feature_names("all")
    assert rotation_profile.schema_version == FEATURE_SCHEMA_VERSION
    assert rotation_profile.tools_run == list(PROFILERS)
    assert set(rotation_profile.timings_s) == {"load", "total", *PROFILERS}
    assert rotation_profile.timings_s["total"] >= sum(
        rotation_profile.timings_s[name] for name in PROFILERS
    )
    assert set(rotation_profile.reasons) == {"profile_models"}  # no scene model installed


def test_a_failing_tool_gives_nan_features_and_a_reason(
    agent: ProfilingAgent, base_image: np.ndarray
) -> None:
    tools = [ExplodingQuality() if tool.name == "profile_quality" else tool for tool in agent.tools]
    profile = ProfilingAgent(tools).profile_arrays(base_image, base_image, scenes.K, scenes.K)
    assert profile.status["profile_quality"] == "failed"
    assert profile.reasons["profile_quality"] == "RuntimeError: simulated bug"
    assert all(math.isnan(profile.features[name]) for name in tool_feature_names("profile_quality"))
    assert profile.features["xfeat_overlap_min"] > 0.9  # the other tools are unaffected


def test_groups_select_tools_and_features_without_changing_values(
    agent: ProfilingAgent, rotation_pair: scenes.Pair, rotation_profile: PairProfile
) -> None:
    scene_agent = ProfilingAgent(agent.tools, groups="scene")
    profile = scene_agent.profile_arrays(
        rotation_pair.image0, rotation_pair.image1, scenes.K, scenes.K
    )
    assert list(profile.features) == feature_names("scene")
    # The appearance tool pools XFeat descriptors, so XFeat runs even for scene features.
    assert profile.tools_run == [
        "profile_quality",
        "profile_xfeat",
        "profile_appearance",
        "profile_scene",
        "profile_models",
    ]
    for name, value in profile.features.items():
        expected = rotation_profile.features[name]
        assert value == pytest.approx(expected, nan_ok=True), name
    geometry = ProfilingAgent(agent.tools, groups="geometry")
    assert [tool.name for tool in geometry.tools] == [
        "profile_orb",
        "profile_xfeat",
        "profile_flow",
    ]
    with pytest.raises(ValueError, match="unknown feature group"):
        ProfilingAgent(agent.tools, groups="semantic")


def test_tools_are_ordered_after_what_they_require() -> None:
    tools = [
        create_profiler(name)
        for name in ("profile_summary", "profile_appearance", "profile_xfeat", "profile_quality")
    ]
    order = [tool.name for tool in ProfilingAgent(tools).tools]
    assert order.index("profile_xfeat") < order.index("profile_appearance")
    assert order[-1] == "profile_summary"


def test_unreadable_images_give_a_nan_profile_not_a_crash(
    agent: ProfilingAgent, tmp_path: Path
) -> None:
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    profile = agent.profile(str(broken), str(tmp_path / "missing.png"), scenes.K, scenes.K)
    assert "cannot decode" in profile.reasons["load"]
    assert profile.tools_run == [] and all(math.isnan(v) for v in profile.features.values())


def test_images_are_decoded_once_and_results_left_in_the_cache(
    agent: ProfilingAgent,
    two_plane_pair: scenes.Pair,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Files at twice the profile resolution: the cached matches must be in THEIR pixels.
    paths = []
    for index, image in enumerate((two_plane_pair.image0, two_plane_pair.image1)):
        path = tmp_path / f"view{index}.png"
        big = cv2.resize(image, (1280, 960), interpolation=cv2.INTER_LINEAR)
        cv2.imwrite(str(path), cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
        paths.append(str(path))
    K_big = np.diag([2.0, 2.0, 1.0]) @ scenes.K
    K_big[:2, 2] = (scenes.K[:2, 2] + 0.5) * 2 - 0.5
    calls: list[str] = []
    real_load = images.load_rgb

    def counting_load(path: str | Path) -> np.ndarray:
        calls.append(str(path))
        return real_load(path)

    monkeypatch.setattr(images, "load_rgb", counting_load)
    ctx = ToolContext()
    profile = agent.profile(paths[0], paths[1], K_big, K_big, ctx)
    assert calls == paths
    assert profile.features["xfeat_rotation_deg"] == pytest.approx(
        rotation_angle_deg(two_plane_pair.R), abs=1.0
    )
    for key in (cache.ORB_CORRESPONDENCES, cache.XFEAT_CORRESPONDENCES):
        matches = ctx.cache[key]
        assert isinstance(matches, Correspondences)
        points0, _, scores, inliers = matches.arrays()
        assert points0[:, 0].max() > 700 and inliers.sum() > 100 and scores.max() <= 1.0
    assert set(ctx.cache[cache.ROTATIONS]) == {"orb", "xfeat"}
    features = ctx.cache[cache.XFEAT_FEATURES]
    assert features.descriptors[0].shape[1] == 64
    # A tool called on its own through the Tool interface reuses the cached images.
    tool = QualityProfiler()
    args = tool.parse_input(
        {"image0": paths[0], "image1": paths[1], "K0": K_big.tolist(), "K1": K_big.tolist()}
    )
    output = tool.run(args, ctx)  # type: ignore[arg-type]
    assert calls == paths and output.features()["sharpness_0"] == profile.features["sharpness_0"]


def test_a_profile_survives_a_json_round_trip(rotation_profile: PairProfile) -> None:
    text = rotation_profile.model_dump_json()

    def reject(constant: str) -> None:
        raise AssertionError(f"profile JSON holds {constant}, which strict JSON readers reject")

    assert json.loads(text, parse_constant=reject)["features"]["model_sky_ratio_0"] is None
    again = PairProfile.model_validate_json(text)
    assert np.array_equal(again.vector(), rotation_profile.vector(), equal_nan=True)
    assert rotation_profile.json_dict()["features"]["model_sky_ratio_0"] is None


def test_xfeat_without_weights_is_unavailable_and_nan(base_image: np.ndarray) -> None:
    tools = [
        create_profiler("profile_quality"),
        XFeatProfiler(XFeatProfileConfig(weights="/nonexistent/xfeat.pt")),
        create_profiler("profile_appearance"),
    ]
    profile = ProfilingAgent(tools).profile_arrays(base_image, base_image, scenes.K, scenes.K)
    assert profile.status["profile_xfeat"] == "unavailable"
    assert "not found" in profile.reasons["profile_xfeat"]
    assert math.isnan(profile.features["xfeat_matches"])
    assert math.isnan(profile.features["appearance_xfeat_dist"])
    assert profile.features["appearance_color_dist"] == 0


def test_end_to_end_on_the_bundled_real_sample(agent: ProfilingAgent, sample_dir: Path) -> None:
    pair = load_dataset(sample_dir).pairs[0]
    assert pair.cam1_from_cam0 is not None
    profile = agent.profile_pair(pair)
    assert all(
        status == "ok" for name, status in profile.status.items() if name != "profile_models"
    )
    features = profile.features
    true_angle = rotation_angle_deg(pair.cam1_from_cam0.rotation)
    assert features["xfeat_rotation_deg"] == pytest.approx(true_angle, abs=3.0)
    assert features["xfeat_matches"] > 300 and features["orb_matches"] > 100
    assert 0.3 < features["xfeat_overlap_min"] <= 1.0
    assert features["scene_outdoor_score_mean"] < 0.5  # an office
    assert not any(math.isinf(value) for value in features.values())
    finite = [name for name in feature_names("all") if math.isfinite(features[name])]
    assert len(finite) == len(feature_names("all")) - len(tool_feature_names("profile_models"))


def test_profile_pair_tool_serves_the_agent_loop(agent: ProfilingAgent, sample_dir: Path) -> None:
    pair = load_dataset(sample_dir).pairs[2]
    tool = ProfilePairTool(agent)
    assert tool.name == "profile_pair"
    raw = {"image0": str(pair.image0), "image1": str(pair.image1), "K0": pair.K0, "K1": pair.K1}
    ctx = ToolContext()
    output = tool.check_output(tool.run(tool.parse_input(raw), ctx))  # type: ignore[arg-type]
    payload = output.model_dump(mode="json")
    assert payload["features"]["model_sky_ratio_0"] is None  # what agentkit puts in traces
    assert payload["features"]["xfeat_matches"] > 100
    assert cache.XFEAT_CORRESPONDENCES in ctx.cache
    with pytest.raises(ValueError, match="works at 640 px"):
        tool.run(tool.parse_input({**raw, "long_side": 320}), ctx)  # type: ignore[arg-type]
