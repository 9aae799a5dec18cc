"""ORB and XFeat geometry features on exact synthetic geometry: rotation, planes, parallax."""

from __future__ import annotations

import math

import _profile_scenes as scenes
import numpy as np
import pytest

from agents.profiling_agent import PairProfile, ProfilingAgent
from tools.profilers.two_view import (
    best_rotation,
    rotation_angle_deg,
    sampson_errors,
    two_view_stats,
)

MATCHERS = ("orb", "xfeat")


@pytest.mark.parametrize("matcher", MATCHERS)
def test_pure_rotation_is_explained_by_a_homography(
    matcher: str,
    rotation_profile: PairProfile,
    two_plane_profile: PairProfile,
    rotation_pair: scenes.Pair,
) -> None:
    rotation, planes = rotation_profile.features, two_plane_profile.features
    assert rotation[f"{matcher}_hf_ratio"] > 0.85
    assert rotation[f"{matcher}_planarity"] > 0.8
    assert rotation[f"{matcher}_hf_ratio"] > planes[f"{matcher}_hf_ratio"] + 0.15
    assert rotation[f"{matcher}_parallax_deg"] < 0.3
    true_angle = rotation_angle_deg(rotation_pair.R)
    assert rotation[f"{matcher}_rotation_deg"] == pytest.approx(true_angle, abs=0.5)
    assert rotation_profile.features["degeneracy_homography"] > 0.85
    assert rotation_profile.features["degeneracy_low_parallax"] > 0.7


@pytest.mark.parametrize("matcher", MATCHERS)
def test_translation_past_two_planes_gives_parallax(
    matcher: str, two_plane_profile: PairProfile, two_plane_pair: scenes.Pair
) -> None:
    features = two_plane_profile.features
    assert features[f"{matcher}_parallax_deg"] > 1.5
    assert features[f"{matcher}_e_inlier_ratio"] > 0.6
    assert features[f"{matcher}_e_inliers"] > 200
    assert features[f"{matcher}_hf_ratio"] < 0.8
    assert features[f"{matcher}_rotation_deg"] == pytest.approx(
        rotation_angle_deg(two_plane_pair.R), abs=1.0
    )
    # Sideways motion: the translation is far from the optical axis.
    assert features[f"{matcher}_forward_motion"] < 0.3
    assert features[f"{matcher}_scale_change"] < 0.05
    assert features["degeneracy_low_parallax"] < 0.3


def test_identical_images_overlap_fully_without_motion(identical_profile: PairProfile) -> None:
    features = identical_profile.features
    assert features["xfeat_overlap_min"] > 0.9
    assert features["xfeat_conf_mean"] > 0.99
    for matcher in MATCHERS:
        assert features[f"{matcher}_disparity"] == 0
        assert features[f"{matcher}_rotation_deg"] < 1e-3
        assert features[f"{matcher}_e_inlier_ratio"] > 0.99
        # No translation at all: E is undefined, so its direction is not reported.
        assert math.isnan(features[f"{matcher}_forward_motion"])
    assert features["rotation_disagreement_deg"] < 1e-3
    assert features["difficulty"] < 0.05


def test_a_textureless_image_gives_zero_matches_and_nan_geometry(
    agent: ProfilingAgent, base_image: np.ndarray
) -> None:
    for image0 in (base_image, scenes.textureless()):
        profile = agent.profile_arrays(image0, scenes.textureless(), scenes.K, scenes.K)
        features = profile.features
        assert profile.status["profile_orb"] == "degenerate"
        assert profile.status["profile_xfeat"] == "degenerate"
        assert "fewer than 8" in profile.reasons["profile_orb"]
        for matcher in MATCHERS:
            assert features[f"{matcher}_matches"] == 0
            assert features[f"{matcher}_e_inliers"] == 0
            assert math.isnan(features[f"{matcher}_hf_ratio"])
            assert math.isnan(features[f"{matcher}_rotation_deg"])
        assert features["xfeat_overlap_min"] == 0
        assert features["degeneracy_few_matches"] == 1 and features["difficulty"] > 0.5
        assert not any(math.isinf(value) for value in features.values())


def test_two_view_stats_with_too_few_matches_is_nan() -> None:
    stats = two_view_stats(np.zeros((5, 2)), np.zeros((5, 2)), scenes.K, scenes.K, (640, 480))
    assert stats.R is None and not stats.inliers.any()
    assert stats.values["e_inliers"] == 0
    assert all(math.isnan(v) for k, v in stats.values.items() if k != "e_inliers")


def test_geometry_helpers_on_exact_data() -> None:
    rng = np.random.default_rng(0)
    R = scenes.rotation(10.0, -4.0, 2.0)
    f0 = rng.normal(size=(50, 3))
    f0 /= np.linalg.norm(f0, axis=1, keepdims=True)
    assert np.allclose(best_rotation(f0, f0 @ R.T), R, atol=1e-9)
    # An exact epipolar pair (F = [t]x R for normalised points) has zero Sampson error.
    X = rng.uniform([-2, -2, 4], [2, 2, 8], (30, 3))
    t = np.array([0.3, 0.1, 0.05])
    x0 = X[:, :2] / X[:, 2:]
    X1 = X @ R.T + t
    x1 = X1[:, :2] / X1[:, 2:]
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    assert np.max(sampson_errors(E, x0, x1)) < 1e-9
