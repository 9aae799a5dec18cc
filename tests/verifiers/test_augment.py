"""Augmented training candidates carry exactly the errors they were drawn with."""

from __future__ import annotations

import numpy as np

from poseagent.verification.augment import (
    AugmentConfig,
    pair_rng,
    perturb_direction,
    perturb_rotation,
    perturbed_candidates,
    synthetic_candidates,
)
from tools.core.metrics import rotation_error_deg, translation_error_deg


def test_perturbations_have_the_requested_angles() -> None:
    rng = np.random.default_rng(0)
    R = perturb_rotation(np.eye(3), 30.0, rng)
    for angle in (0.1, 5.0, 120.0):
        assert abs(rotation_error_deg(perturb_rotation(R, angle, rng), R) - angle) < 1e-6
        t = np.array([0.3, -0.2, 0.9])
        turned = perturb_direction(t, angle, rng)
        assert abs(np.linalg.norm(turned) - 1.0) < 1e-9
        assert abs(translation_error_deg(turned, t) - min(angle, 180 - angle)) < 1e-6


def test_synthetic_candidates_span_the_error_range_with_exact_labels() -> None:
    rng = pair_rng("set/pair", 0)
    R_gt, t_gt = perturb_rotation(np.eye(3), 10.0, rng), np.array([1.0, 0.0, 0.2])
    candidates = synthetic_candidates(R_gt, t_gt, 400, rng, AugmentConfig(twisted_probability=0.1))
    e_R = np.array([c.e_R for c in candidates])
    e_t = np.array([c.e_t for c in candidates])
    assert e_R.min() < 0.1 and e_R.max() > 90
    assert e_t.min() < 0.1 and e_t.max() > 45 and e_t.max() <= 90
    for c in candidates[:50]:
        assert abs(c.e_R - rotation_error_deg(c.R, R_gt)) < 1e-9
        assert abs(c.e_t - translation_error_deg(c.t, t_gt)) < 1e-9


def test_augmentation_is_repeatable_per_pair() -> None:
    R, t = np.eye(3), np.array([0.0, 0.0, 1.0])
    first = perturbed_candidates(R, t, R, t, 3, pair_rng("a/b", 1))
    second = perturbed_candidates(R, t, R, t, 3, pair_rng("a/b", 1))
    assert [c.e_R for c in first] == [c.e_R for c in second]
    assert [c.e_R for c in first] != [
        c.e_R for c in perturbed_candidates(R, t, R, t, 3, pair_rng("a/c", 1))
    ]
