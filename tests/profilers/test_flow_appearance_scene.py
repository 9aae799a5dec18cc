"""Dense flow, appearance change and scene substitutes on images with known content."""

from __future__ import annotations

import math

import _profile_scenes as scenes
import numpy as np
import pytest

from agentkit.tool import ToolContext
from agents.profiling_agent import PairProfile
from tools.profilers.appearance import AppearanceProfiler
from tools.profilers.base import ProfileOutput
from tools.profilers.flow import FlowProfiler
from tools.profilers.images import pair_from_arrays
from tools.profilers.scene import SceneProfiler


def run(
    tool: FlowProfiler | AppearanceProfiler | SceneProfiler, image0: np.ndarray, image1: np.ndarray
) -> ProfileOutput:
    return tool.profile(pair_from_arrays(image0, image1, scenes.K, scenes.K), ToolContext())


def outdoor_image(seed: int = 0) -> np.ndarray:
    """Smooth blue sky over the top 40%, textured green foliage below."""
    rng = np.random.default_rng(seed)
    image = np.zeros((scenes.HEIGHT, scenes.WIDTH, 3), dtype=np.uint8)
    horizon = int(0.4 * scenes.HEIGHT)
    ramp = np.linspace(0, 30, horizon)[:, None, None]
    image[:horizon] = np.clip(np.array([90.0, 150.0, 230.0]) + ramp, 0, 255).astype(np.uint8)
    foliage = rng.normal(0, 35, (scenes.HEIGHT - horizon, scenes.WIDTH, 1))
    base = np.array([50.0, 130.0, 40.0])
    image[horizon:] = np.clip(base + foliage * np.array([0.5, 1.0, 0.5]), 0, 255).astype(np.uint8)
    return image


def test_identical_images_have_no_flow_and_no_appearance_change(
    identical_profile: PairProfile,
) -> None:
    features = identical_profile.features
    assert features["flow_magnitude_median"] < 1e-3
    assert features["flow_spatial_std"] < 1e-3
    assert features["flow_warp_residual"] < 1e-3
    for name in ("color", "gist", "thumbnail", "xfeat"):
        assert features[f"appearance_{name}_dist"] < 1e-6


def test_flow_measures_a_shift_and_separates_it_from_a_roll() -> None:
    shifted = run(FlowProfiler(), *scenes.shifted_pair((16, 8))).features()
    # A (16, 8) px shift is 2.24% of the 800 px diagonal, the same everywhere.
    assert shifted["flow_magnitude_median"] == pytest.approx(np.hypot(16, 8) / 800, rel=0.05)
    assert shifted["flow_spatial_std"] < 1e-3
    assert shifted["flow_warp_residual"] < 0.01
    texture = scenes.smooth_texture(3)
    rolled = run(FlowProfiler(), texture, scenes.rolled(texture, 5.0)).features()
    # Rolling moves the border by ~5% of the diagonal and the centre not at all.
    assert rolled["flow_spatial_std"] > 0.01
    assert rolled["flow_magnitude_p90"] > 1.3 * rolled["flow_magnitude_median"]


def test_appearance_change_grows_with_recolouring_and_content(base_image: np.ndarray) -> None:
    tinted = base_image.copy()
    tinted[..., 2] = (tinted[..., 2] * 0.3).astype(np.uint8)
    tool = AppearanceProfiler()
    recoloured = run(tool, base_image, tinted).features()
    other_scene = run(tool, base_image, scenes.texture(99)).features()
    same = run(tool, base_image, base_image).features()
    assert recoloured["appearance_color_dist"] > same["appearance_color_dist"] + 0.05
    assert other_scene["appearance_thumbnail_dist"] > 0.5
    assert other_scene["appearance_gist_dist"] > same["appearance_gist_dist"]
    # Without profile_xfeat in the run, the pooled-descriptor distance is NaN, with a reason.
    output = run(tool, base_image, tinted)
    assert math.isnan(output.features()["appearance_xfeat_dist"])
    assert "no XFeat features" in output.message


def test_scene_cues_separate_outdoor_from_indoor_like_images(base_image: np.ndarray) -> None:
    gray = np.repeat(scenes.texture(3).mean(axis=2, keepdims=True), 3, axis=2).astype(np.uint8)
    out = run(SceneProfiler(), outdoor_image(), gray).features()
    assert 0.3 < out["scene_sky_ratio_0"] < 0.5
    assert out["scene_vegetation_ratio_0"] > 0.3
    assert out["scene_outdoor_score_0"] > 0.8
    assert out["scene_sky_ratio_1"] < 0.05 and out["scene_vegetation_ratio_1"] == 0
    assert out["scene_outdoor_score_1"] < 0.3
    assert out["scene_sky_ratio_absdiff"] > 0.3
    assert np.isclose(
        out["scene_outdoor_score_mean"],
        (out["scene_outdoor_score_0"] + out["scene_outdoor_score_1"]) / 2,
    )


def test_textureless_ratio(base_image: np.ndarray) -> None:
    out = run(SceneProfiler(), scenes.textureless(), base_image).features()
    assert out["scene_textureless_ratio_0"] == 1.0
    assert out["scene_textureless_ratio_1"] < 0.2
    # A flat mid-gray frame is no sky: it does not reach the top as a bright or blue region.
    assert out["scene_sky_ratio_0"] == 0.0
