"""Epipolar helpers on exact synthetic geometry."""

from __future__ import annotations

import _verifier_scenes as scenes
import numpy as np

from poseagent.verification.augment import axis_angle, perturb_rotation
from tools.verifiers.epipolar import (
    cheirality_fraction,
    direction_angle_folded_deg,
    normalised_points,
    sampson_angles,
    translation_given_rotation,
    unit_bearings,
)


def _normalised(scene: scenes.Scene) -> tuple[np.ndarray, np.ndarray]:
    keep = scene.is_inlier
    return (
        normalised_points(scene.points0[keep], scene.K0),
        normalised_points(scene.points1[keep], scene.K1),
    )


def test_sampson_is_small_for_the_true_pose_and_grows_with_error() -> None:
    scene = scenes.make_scene(0, noise_px=0.0, outliers=0.0)
    x0, x1 = _normalised(scene)
    assert np.max(sampson_angles(scene.R, scene.t, x0, x1)) < 1e-9
    wrong = perturb_rotation(scene.R, 2.0, np.random.default_rng(1))
    assert np.median(sampson_angles(wrong, scene.t, x0, x1)) > 1e-3


def test_sampson_is_infinite_without_translation() -> None:
    scene = scenes.make_scene(0)
    x0, x1 = _normalised(scene)
    assert np.all(np.isinf(sampson_angles(scene.R, np.zeros(3), x0, x1)))


def test_cheirality_separates_the_twisted_pair_and_sign_of_t() -> None:
    scene = scenes.make_scene(2, noise_px=0.0, outliers=0.0)
    x0, x1 = _normalised(scene)
    f0, f1 = unit_bearings(x0), unit_bearings(x1)
    twisted = axis_angle(scene.t, 180.0) @ scene.R
    # The twisted pair has the same epipolar geometry ...
    assert np.max(sampson_angles(twisted, scene.t, x0, x1)) < 1e-9
    # ... but puts the points behind a camera; so does the opposite translation.
    assert cheirality_fraction(scene.R, scene.t, f0, f1) == 1.0
    assert cheirality_fraction(twisted, scene.t, f0, f1) < 0.05
    assert cheirality_fraction(scene.R, -scene.t, f0, f1) < 0.05


def test_translation_given_rotation_recovers_the_direction() -> None:
    scene = scenes.make_scene(3, noise_px=0.3, outliers=0.0)
    x0, x1 = _normalised(scene)
    t = translation_given_rotation(scene.R, unit_bearings(x0), unit_bearings(x1))
    assert t is not None
    assert direction_angle_folded_deg(t, scene.t) < 1.0
