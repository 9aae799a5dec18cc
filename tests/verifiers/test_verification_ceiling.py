"""The verification-ceiling study (benchmarks/bench_verification_ceiling.py) on synthetic scenes."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import _verifier_scenes as scenes
import numpy as np
import pytest

from poseagent.tables.candidates import candidate_row
from poseagent.verification.augment import perturb_rotation
from tools.core.candidate import PoseCandidate
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_verification_ceiling.py"


@pytest.fixture(scope="module")
def ceiling() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_verification_ceiling", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


def _pair(scene: scenes.Scene, R_gt: np.ndarray, t_gt: np.ndarray) -> ImagePair:
    return ImagePair(
        pair_id="p",
        image0=Path("a.png"),
        image1=Path("b.png"),
        K0=scene.K0.tolist(),
        K1=scene.K1.tolist(),
        cam1_from_cam0=RelativePose.from_Rt(R_gt, t_gt),
    )


def _inputs(
    scene: scenes.Scene, pair: ImagePair, poses: dict[str, np.ndarray]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Each estimator's table row and its cached inliers (a third of the true inliers each)."""
    inlier_index = np.flatnonzero(scene.is_inlier)
    stored: dict[str, Any] = {}
    rows = {}
    for k, (name, R) in enumerate(poses.items()):
        mine = inlier_index[k :: len(poses)]
        stored[f"{name}:p0"] = scene.points0[mine]
        stored[f"{name}:p1"] = scene.points1[mine]
        stored[f"{name}:R"] = R
        candidate = PoseCandidate(
            estimator=name, status="ok", cam1_from_cam0=RelativePose.from_Rt(R, scene.t)
        )
        rows[name] = candidate_row("synthetic", pair, candidate, "hash")
    return stored, rows


def test_consensus_and_the_cheats_pick_the_true_pose(ceiling: ModuleType) -> None:
    scene = scenes.make_scene(3, n=600, outliers=0.0)
    rng = np.random.default_rng(0)
    poses = {
        "a": perturb_rotation(scene.R, 4.0, rng),
        "b": scene.R,
        "c": perturb_rotation(scene.R, 8.0, rng),
    }
    pair = _pair(scene, scene.R, scene.t)
    stored, rows = _inputs(scene, pair, poses)
    predicted = {"a": 1.0, "b": 2.0, "c": 3.0}  # a verifier that prefers the 4°-off pose

    agent = (["a", "c"], "a")  # ran a then c, returned a
    result = ceiling.analyse_pair("synthetic", pair, stored, rows, "a", predicted, agent)
    alone = ceiling.analyse_pair("synthetic", pair, stored, rows, "a", predicted, (["a"], "a"))

    errors = {name: rows[name]["e_max"] for name in poses}
    picked = result.picked_errors
    assert picked[ceiling.BEST] == pytest.approx(errors["a"])
    assert picked[ceiling.LEARNED] == pytest.approx(errors["a"])
    for strategy in (*ceiling.SELECTION_COSTS, ceiling.ORACLE):
        assert picked[strategy] == pytest.approx(errors["b"]), strategy
    # Refined on every estimator's inliers, the 4°-off pick moves at least halfway to the truth.
    for strategy in (ceiling.BEST_REFINED, ceiling.LEARNED_REFINED, ceiling.AGENT_REFINED):
        assert picked[strategy] < 0.5 * errors["a"], (strategy, picked[strategy], errors["a"])
    assert picked[ceiling.AGENT] == pytest.approx(errors["a"])
    # With one estimator run there is nothing to combine: the agent's pose stays as it was.
    assert alone.picked_errors[ceiling.AGENT_REFINED] == pytest.approx(errors["a"])
    assert result.pose_mismatch == 0
    # The truth explains the other estimators' inliers better than the 4°-off estimate.
    assert result.gt_worse is False


def test_a_wrong_ground_truth_is_flagged_and_mismatched_reruns_counted(
    ceiling: ModuleType,
) -> None:
    scene = scenes.make_scene(4, n=600, outliers=0.0)
    rng = np.random.default_rng(1)
    wrong_gt = perturb_rotation(scene.R, 3.0, rng)
    pair = _pair(scene, wrong_gt, scene.t)
    poses = {"a": scene.R, "b": perturb_rotation(scene.R, 6.0, rng)}
    stored, rows = _inputs(scene, pair, poses)
    stored["b:R"] = scene.R  # the rerun of b came out differently from the table

    result = ceiling.analyse_pair("synthetic", pair, stored, rows, "a", None)

    assert ceiling.LEARNED not in result.picked_errors
    # The images' geometry prefers estimate a to the (3°-off) ground truth.
    assert result.gt_worse is True
    assert result.pose_mismatch == 1
