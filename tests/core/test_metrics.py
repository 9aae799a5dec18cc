import math

import numpy as np
import pytest

from tools.core.metrics import (
    mean_average_accuracy,
    pose_auc,
    pose_error,
    pose_errors,
    rotation_error_deg,
    summarize_errors,
    translation_error_deg,
)
from tools.core.pose import RelativePose


def rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def test_auc_matches_hand_computation() -> None:
    # errors 1, 3, 6: recall steps 1/3, 2/3, 1; trapezoids worked by hand in the comments.
    # @5: 1/6 + 1 + 4/3 = 2.5 -> 0.5 ; @10: 1/6 + 1 + 2.5 + 4 = 7.6667 -> 0.76667
    auc5, auc10 = pose_auc([6.0, 1.0, 3.0], [5.0, 10.0])
    assert auc5 == pytest.approx(0.5)
    assert auc10 == pytest.approx(23 / 30)


def test_auc_of_perfect_and_failed_sets() -> None:
    assert pose_auc([0.0, 0.0], [5.0]) == [pytest.approx(1.0)]
    assert pose_auc([180.0, 180.0], [5.0, 10.0, 20.0]) == [0.0, 0.0, 0.0]


def test_auc_rejects_nan_and_empty() -> None:
    with pytest.raises(ValueError, match="NaN"):
        pose_auc([1.0, float("nan")], [5.0])
    with pytest.raises(ValueError, match="at least one"):
        pose_auc([], [5.0])


def test_maa_matches_hand_computation() -> None:
    # fractions under 1..10 degrees: 0, 1/3, 1/3, 2/3 x3, 1 x4 -> 20/30
    assert mean_average_accuracy([1.0, 3.0, 6.0]) == pytest.approx(2 / 3)


def test_rotation_error() -> None:
    assert rotation_error_deg(rot_z(10), rot_z(0)) == pytest.approx(10.0)
    assert rotation_error_deg(rot_z(30), rot_z(-15)) == pytest.approx(45.0)
    assert rotation_error_deg(np.eye(3), np.eye(3)) == pytest.approx(0.0, abs=1e-6)


def test_translation_error_folds_sign() -> None:
    assert translation_error_deg([1, 0, 0], [1, 0, 0]) == pytest.approx(0.0, abs=1e-6)
    assert translation_error_deg([-1, 0, 0], [1, 0, 0]) == pytest.approx(0.0, abs=1e-6)
    assert translation_error_deg([1, 1, 0], [1, 0, 0]) == pytest.approx(45.0)
    assert translation_error_deg([-1, 1, 0], [1, 0, 0]) == pytest.approx(45.0)
    assert translation_error_deg([0, 1, 0], [1, 0, 0]) == pytest.approx(90.0)
    assert translation_error_deg([0, 0, 0], [1, 0, 0]) == 90.0
    assert translation_error_deg([1, 0, 0], [0, 0, 0]) == 0.0


def test_pose_error_is_max_and_failure_is_180() -> None:
    truth = RelativePose.from_Rt(np.eye(3), [1, 0, 0])
    estimate = RelativePose.from_Rt(rot_z(3), [1, 1, 0])
    e_R, e_t = pose_errors(estimate, truth)
    assert e_R == pytest.approx(3.0)
    assert e_t == pytest.approx(45.0)
    assert pose_error(estimate, truth) == pytest.approx(45.0)
    assert pose_error(None, truth) == 180.0


def test_summary_has_all_columns() -> None:
    summary = summarize_errors([1.0, 3.0, 6.0])
    assert summary["auc@5"] == pytest.approx(0.5)
    assert summary["median_error"] == 3.0
    assert set(summary) == {"auc@5", "auc@10", "auc@20", "maa@10", "median_error", "n"}
