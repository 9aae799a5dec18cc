"""The shared robust solver on synthetic two-view scenes with known cam1_from_cam0."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tools.core.metrics import rotation_error_deg, translation_error_deg
from tools.core.pose import RelativePose
from tools.estimators.base import SolverOptions, solve_relative_pose

K0 = np.array([[520.0, 0, 320], [0, 515.0, 240], [0, 0, 1]])
K1 = np.array([[610.0, 0, 300], [0, 600.0, 250], [0, 0, 1]])


def synthetic_scene(
    n: int = 300, noise_px: float = 0.0, outlier_fraction: float = 0.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, RelativePose]:
    """Random 3D points in front of camera 0 projected into both cameras.

    ``x1 = R x0 + t``: the ground truth is cam1_from_cam0 by construction.
    """
    rng = np.random.default_rng(seed)
    R, _ = cv2.Rodrigues(np.array([0.08, -0.15, 0.05]))
    t = np.array([0.7, -0.1, 0.2])
    X0 = rng.uniform([-3, -2, 4], [3, 2, 10], (n, 3))
    X1 = X0 @ R.T + t

    def project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
        x = X @ K.T
        return x[:, :2] / x[:, 2:]

    p0 = project(K0, X0) + rng.normal(0, noise_px, (n, 2))
    p1 = project(K1, X1) + rng.normal(0, noise_px, (n, 2))
    outliers = rng.random(n) < outlier_fraction
    p1[outliers] = rng.uniform([0, 0], [640, 480], (int(outliers.sum()), 2))
    return p0, p1, RelativePose.from_Rt(R, t)


def test_solver_returns_cam1_from_cam0_exactly_on_clean_matches() -> None:
    p0, p1, truth = synthetic_scene()
    result = solve_relative_pose(p0, p1, K0, K1, SolverOptions())
    assert result.status == "ok"
    assert result.pose is not None
    assert rotation_error_deg(result.pose.rotation, truth.rotation) < 1e-3
    # t has unit norm and the same sign as the truth (cheirality fixes it on clean data)
    assert np.linalg.norm(result.pose.translation) == pytest.approx(1.0)
    direction = truth.translation / np.linalg.norm(truth.translation)
    assert np.allclose(result.pose.translation, direction, atol=1e-4)
    assert result.inliers.all()


def test_solver_is_not_the_inverse_convention() -> None:
    p0, p1, truth = synthetic_scene()
    swapped = solve_relative_pose(p1, p0, K1, K0)
    assert swapped.pose is not None
    inverse = truth.inverse()
    assert rotation_error_deg(swapped.pose.rotation, inverse.rotation) < 1e-3
    assert rotation_error_deg(swapped.pose.rotation, truth.rotation) > 5


def test_solver_is_accurate_with_noise_and_outliers() -> None:
    p0, p1, truth = synthetic_scene(n=500, noise_px=0.5, outlier_fraction=0.3, seed=1)
    result = solve_relative_pose(p0, p1, K0, K1, SolverOptions(max_epipolar_error=1.5))
    assert result.status == "ok" and result.pose is not None
    assert rotation_error_deg(result.pose.rotation, truth.rotation) < 0.5
    assert translation_error_deg(result.pose.translation, truth.translation) < 2.0
    assert 0.6 < result.inliers.mean() < 0.8


def test_solver_is_deterministic_for_a_seed() -> None:
    p0, p1, _ = synthetic_scene(n=400, noise_px=1.0, outlier_fraction=0.4, seed=2)
    first = solve_relative_pose(p0, p1, K0, K1, SolverOptions(seed=7))
    second = solve_relative_pose(p0, p1, K0, K1, SolverOptions(seed=7))
    assert first.pose == second.pose
    assert np.array_equal(first.inliers, second.inliers)


def test_refinement_can_be_switched_off() -> None:
    p0, p1, truth = synthetic_scene(n=300, noise_px=0.5, seed=3)
    result = solve_relative_pose(p0, p1, K0, K1, SolverOptions(refine=False))
    assert result.pose is not None
    assert rotation_error_deg(result.pose.rotation, truth.rotation) < 1.0


def test_skewed_intrinsics_are_handled_exactly() -> None:
    p0, p1, truth = synthetic_scene()
    skewed = K0.copy()
    skewed[0, 1] = 5.0
    # re-project camera-0 points through the skewed K (same bearings)
    homogeneous = np.column_stack([p0, np.ones(len(p0))]) @ (skewed @ np.linalg.inv(K0)).T
    result = solve_relative_pose(homogeneous[:, :2] / homogeneous[:, 2:], p1, skewed, K1)
    assert result.pose is not None
    assert rotation_error_deg(result.pose.rotation, truth.rotation) < 1e-3


@pytest.mark.parametrize("n", [0, 1, 4])
def test_fewer_than_five_matches_is_degenerate(n: int) -> None:
    p0, p1, _ = synthetic_scene()
    result = solve_relative_pose(p0[:n], p1[:n], K0, K1)
    assert result.status == "degenerate"
    assert result.pose is None
    assert result.inliers.shape == (n,)
    assert "5" in result.message


def test_too_few_inliers_is_degenerate() -> None:
    rng = np.random.default_rng(0)
    p0 = rng.uniform(0, 640, (40, 2))
    p1 = rng.uniform(0, 640, (40, 2))
    result = solve_relative_pose(p0, p1, K0, K1, SolverOptions(min_inliers=30))
    assert result.status == "degenerate"
    assert "inliers" in result.message


def test_misuse_raises_value_error() -> None:
    p0, p1, _ = synthetic_scene(n=10)
    with pytest.raises(ValueError, match="differ in length"):
        solve_relative_pose(p0, p1[:9], K0, K1)
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        solve_relative_pose(np.zeros((10, 3)), p1, K0, K1)
    with pytest.raises(ValueError, match="non-finite"):
        bad = p0.copy()
        bad[0, 0] = np.nan
        solve_relative_pose(bad, p1, K0, K1)
    with pytest.raises(ValueError, match="K1"):
        solve_relative_pose(p0, p1, K0, np.eye(2))


def test_solver_options_are_frozen_and_validated() -> None:
    options = SolverOptions()
    with pytest.raises(ValueError):
        options.seed = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        SolverOptions(max_epipolar_error=0)
    with pytest.raises(ValueError):
        SolverOptions(unknown=1)  # type: ignore[call-arg]


def test_points_that_do_not_move_are_degenerate() -> None:
    p0, _, _ = synthetic_scene()
    result = solve_relative_pose(p0, p0.copy(), K0, K0)
    assert result.status == "degenerate"
    assert "barely move" in result.message
