"""``profile_quality`` on generated images whose blur, texture and exposure are known."""

from __future__ import annotations

import _profile_scenes as scenes
import numpy as np
import pytest

from agentkit.tool import ToolContext
from tools.profilers.base import ProfileOutput
from tools.profilers.grid import grid_occupancy, grid_uniformity
from tools.profilers.images import pair_from_arrays
from tools.profilers.quality import QualityProfiler


def quality(image0: np.ndarray, image1: np.ndarray) -> ProfileOutput:
    images = pair_from_arrays(image0, image1, scenes.K, scenes.K)
    return QualityProfiler().profile(images, ToolContext())


def test_a_blurred_copy_is_less_sharp_and_has_fewer_corners(base_image: np.ndarray) -> None:
    out = quality(base_image, scenes.blurred(base_image)).features()
    assert out["sharpness_1"] < out["sharpness_0"] - 1.0
    assert out["sharpness_absdiff"] > 1.0
    assert out["fast_count_1"] < 0.2 * out["fast_count_0"]
    assert out["fast_count_abslogratio"] > 1.0
    # Blur keeps the histogram roughly; the gray mean does not move.
    assert out["brightness_mean_absdiff"] < 0.01


def test_a_textureless_image_has_no_corners_and_zero_entropy(base_image: np.ndarray) -> None:
    output = quality(base_image, scenes.textureless())
    out = output.features()
    assert output.status == "ok"
    assert out["fast_count_1"] == 0 and out["fast_uniformity_1"] == 0
    assert out["sharpness_1"] == 0 and out["entropy_1"] == 0 and out["contrast_1"] == 0
    assert out["fast_count_0"] > 500 and out["fast_uniformity_0"] > 0.9
    assert all(np.isfinite(value) for value in out.values())


def test_brightness_and_contrast_changes_show_up(base_image: np.ndarray) -> None:
    darker = scenes.reexposed(base_image, gain=0.5, offset=10)
    out = quality(base_image, darker).features()
    assert out["brightness_mean_1"] < out["brightness_mean_0"] - 0.15
    assert out["brightness_mean_absdiff"] > 0.15
    assert out["brightness_std_1"] < 0.6 * out["brightness_std_0"]
    assert out["brightness_std_absdiff"] > 0.04
    same = quality(base_image, base_image).features()
    assert same["brightness_mean_absdiff"] == 0 and same["contrast_absdiff"] == 0


def test_a_black_image_has_zero_contrast_not_a_division_error() -> None:
    out = quality(scenes.textureless(0), scenes.textureless(255)).features()
    assert out["contrast_0"] == 0 and out["brightness_mean_1"] == pytest.approx(1.0)


def test_grid_spread_statistics() -> None:
    size = (640, 480)
    assert grid_occupancy(np.zeros((0, 2)), size) == 0.0
    assert grid_uniformity(np.zeros((0, 2)), size) == 0.0
    one_cell = np.full((50, 2), 10.0)
    assert grid_occupancy(one_cell, size) == 1 / 64 and grid_uniformity(one_cell, size) == 0.0
    centres = np.array([[(c + 0.5) * 80, (r + 0.5) * 60] for r in range(8) for c in range(8)])
    assert grid_occupancy(centres, size) == 1.0
    assert np.isclose(grid_uniformity(centres, size), 1.0)
