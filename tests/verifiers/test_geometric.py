"""The geometric verifier: features, model files, ranking on synthetic scenes, the tool."""

from __future__ import annotations

import json
from pathlib import Path

import _verifier_scenes as scenes
import numpy as np
import pytest

from agentkit.tool import ToolContext
from poseagent.verification.augment import (
    pair_rng,
    perturb_direction,
    perturb_rotation,
    synthetic_candidates,
)
from poseagent.verification.geometric_training import (
    FeatureSet,
    GeometricTrainConfig,
    fit_geometric,
)
from tools.core.candidate import Correspondences, PoseCandidate
from tools.core.dataset import load_dataset
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose
from tools.profilers import cache
from tools.profilers.images import pair_from_arrays
from tools.verifiers.features import (
    FEATURE_NAMES,
    CandidateSignals,
    PreparedEvidence,
    candidate_features,
    peer_features,
    with_peers,
)
from tools.verifiers.geometric import (
    PEERS_CACHE_KEY,
    GeometricModel,
    GeometricVerifierTool,
    ModelUnavailableError,
    packaged_model_path,
)

SIGNALS = CandidateSignals()


def _prepared(seed: int) -> tuple[scenes.Scene, PreparedEvidence]:
    scene = scenes.make_scene(seed)
    return scene, PreparedEvidence.from_evidence(
        scenes.scene_evidence(scene, seed), scene.K0, scene.K1
    )


@pytest.fixture(scope="module")
def synthetic_model() -> GeometricModel:
    """A small model trained here on synthetic scenes and synthetic candidates only."""
    rows, e_R, e_t = [], [], []
    for seed in range(12):
        scene, prepared = _prepared(seed)
        for c in synthetic_candidates(scene.R, scene.t, 40, pair_rng(str(seed), 0)):
            rows.append(candidate_features(prepared, c.R, c.t, SIGNALS))
            e_R.append(c.e_R)
            e_t.append(c.e_t)
    n = len(rows)
    features = FeatureSet(
        np.array(rows),
        np.array(e_R),
        np.array(e_t),
        np.array(["synthetic"] * n, dtype=object),
        np.array(["x"] * n, dtype=object),
        np.array([""] * n, dtype=object),
    )
    return fit_geometric(features, GeometricTrainConfig(n_estimators=60, max_depth=4))


def test_features_follow_the_declared_names() -> None:
    scene, prepared = _prepared(0)
    features = candidate_features(
        prepared, scene.R, scene.t, CandidateSignals("sift", 100, 80, 0.8, 0.5)
    )
    assert features.shape == (len(FEATURE_NAMES),)
    named = dict(zip(FEATURE_NAMES, features, strict=True))
    assert named["est_is_sift"] == 1.0 and named["est_is_xfeat"] == 0.0
    assert named["xfeat_frac@4"] > 0.7  # 80% inliers at 0.5 px noise
    assert named["xfeat_cheirality_best"] > 0.95
    assert named["xfeat_rot_agree_deg"] == pytest.approx(0.2, abs=1e-6)
    assert np.isnan(named["orb_rot_agree_deg"])  # no ORB rotation in this evidence


@pytest.mark.parametrize("seed", [100, 101, 102, 103])
def test_correct_pose_ranks_above_perturbed_ones(
    synthetic_model: GeometricModel, seed: int
) -> None:
    scene, prepared = _prepared(seed)
    rng = np.random.default_rng(seed)
    poses = {
        "correct": (perturb_rotation(scene.R, 0.05, rng), scene.t),
        "rotation_3deg": (perturb_rotation(scene.R, 3.0, rng), scene.t),
        "translation_15deg": (scene.R, perturb_direction(scene.t, 15.0, rng)),
    }
    X = np.stack([candidate_features(prepared, R, t, SIGNALS) for R, t in poses.values()])
    e_R, e_t = synthetic_model.predict(X)
    score = np.maximum(e_R, e_t)
    assert score[0] < score[1] and score[0] < score[2], dict(zip(poses, score, strict=True))


def test_peer_features_measure_agreement_with_other_candidates() -> None:
    rng = np.random.default_rng(0)
    R, t = perturb_rotation(np.eye(3), 10.0, rng), np.array([0.0, 0.6, 0.8])
    peers = [
        (perturb_rotation(R, 1.0, rng), t),
        (perturb_rotation(R, 3.0, rng), t),
        (perturb_rotation(R, 40.0, rng), perturb_direction(t, 30.0, rng)),
    ]
    values = peer_features(R, t, peers)
    assert values["peers_n"] == 3
    assert values["peers_min_dmax_deg"] == pytest.approx(1.0, abs=1e-6)
    assert values["peers_median_dR_deg"] == pytest.approx(3.0, abs=1e-6)
    assert np.isnan(peer_features(R, t, [])["peers_median_dmax_deg"])


def test_with_peers_recomputes_only_the_peer_columns() -> None:
    scene, prepared = _prepared(3)
    rng = np.random.default_rng(1)
    t = scene.t * 3.0  # any scale: only the direction counts
    peers = [(perturb_rotation(scene.R, 2.0, rng), perturb_direction(scene.t, 5.0, rng))]
    alone = candidate_features(prepared, scene.R, t, SIGNALS)
    with_one = candidate_features(prepared, scene.R, t, SIGNALS, peers)
    assert np.array_equal(with_peers(alone, scene.R, t, peers), with_one, equal_nan=True)
    assert np.array_equal(with_peers(with_one, scene.R, t, []), alone, equal_nan=True)
    assert not np.array_equal(alone, with_one, equal_nan=True)


def test_model_round_trips_and_rejects_foreign_files(
    synthetic_model: GeometricModel, tmp_path: Path
) -> None:
    path = tmp_path / "model.json"
    synthetic_model.save(path)
    loaded = GeometricModel.load(path)
    scene, prepared = _prepared(5)
    X = candidate_features(prepared, scene.R, scene.t, SIGNALS)[None]
    assert np.allclose(loaded.predict(X), synthetic_model.predict(X))
    payload = json.loads(path.read_text())
    payload["feature_names"] = payload["feature_names"][:-1]
    path.write_text(json.dumps(payload))
    with pytest.raises(ModelUnavailableError, match="another feature set"):
        GeometricModel.load(path)
    with pytest.raises(ModelUnavailableError, match="not found"):
        GeometricModel.load(tmp_path / "absent.json")


def _context_with_profile(scene: scenes.Scene, image0: str, image1: str) -> ToolContext:
    """A run context as the profiling agent leaves it for this pair (matches, rotations)."""
    evidence = scenes.scene_evidence(scene)
    ctx = ToolContext()
    blank = np.zeros((480, 640, 3), dtype=np.uint8)
    ctx.cache[cache.IMAGES] = pair_from_arrays(
        blank, blank, scene.K0, scene.K1, source=(image0, image1)
    )
    for name, key in (("orb", cache.ORB_CORRESPONDENCES), ("xfeat", cache.XFEAT_CORRESPONDENCES)):
        m = evidence.matches[name]
        ctx.cache[key] = Correspondences.from_arrays(m.points0, m.points1, m.scores, m.inliers)
    ctx.cache[cache.ROTATIONS] = dict(evidence.rotations)
    return ctx


def test_tool_reads_the_profile_from_the_run_context(synthetic_model: GeometricModel) -> None:
    scene = scenes.make_scene(200)
    tool = GeometricVerifierTool(synthetic_model, profilers=[])
    ctx = _context_with_profile(scene, "a.png", "b.png")
    outputs = {}
    for name, R in (
        ("correct", scene.R),
        ("wrong", perturb_rotation(scene.R, 5.0, np.random.default_rng(0))),
    ):
        candidate = PoseCandidate(
            estimator="sift",
            status="ok",
            num_matches=300,
            num_inliers=200,
            inlier_ratio=0.66,
            cam1_from_cam0=RelativePose.from_Rt(R, scene.t),
        )
        raw = {
            "image0": "a.png",
            "image1": "b.png",
            "K0": scene.K0.tolist(),
            "K1": scene.K1.tolist(),
            "candidate": candidate.model_dump(mode="json"),
        }
        outputs[name] = tool.run(tool.parse_input(raw), ctx)
    assert outputs["correct"].status == "ok"
    assert max(outputs["correct"].e_R_hat, outputs["correct"].e_t_hat) < max(
        outputs["wrong"].e_R_hat, outputs["wrong"].e_t_hat
    )
    # The second candidate reused the prepared evidence of the first, and was compared with it.
    assert outputs["wrong"].pair_time_s == 0.0
    assert len(ctx.cache[PEERS_CACHE_KEY][1]) == 2


def test_tool_scores_failures_as_failures(synthetic_model: GeometricModel) -> None:
    tool = GeometricVerifierTool(synthetic_model, profilers=[])
    K = scenes.K.tolist()
    failed = PoseCandidate(estimator="sift", status="degenerate")
    out = tool.run(
        tool.parse_input(
            {
                "image0": "a",
                "image1": "b",
                "K0": K,
                "K1": K,
                "candidate": failed.model_dump(mode="json"),
            }
        ),
        ToolContext(),
    )
    assert (out.status, out.e_R_hat, out.e_t_hat) == ("no_pose", 180.0, 180.0)
    ok = PoseCandidate(
        estimator="sift",
        status="ok",
        cam1_from_cam0=RelativePose.from_Rt(np.eye(3), np.array([1.0, 0.0, 0.0])),
    )
    missing = tool.run(
        tool.parse_input(
            {
                "image0": "/nonexistent0.png",
                "image1": "/nonexistent1.png",
                "K0": K,
                "K1": K,
                "candidate": ok.model_dump(mode="json"),
            }
        ),
        ToolContext(),
    )
    assert missing.status == "failed" and "not found" in missing.message


def _shipped_verdict(
    tool: GeometricVerifierTool,
    pair: ImagePair,
    pose: RelativePose,
    ctx: ToolContext,
    *,
    estimator: str,
    inliers: int,
) -> float:
    """The shipped model's predicted max error for ``pose`` on ``pair``, given as a candidate
    of ``estimator`` with ``inliers`` of 800 matches."""
    candidate = PoseCandidate(
        estimator=estimator,
        status="ok",
        num_matches=800,
        num_inliers=inliers,
        inlier_ratio=inliers / 800,
        cam1_from_cam0=pose,
    )
    raw = {
        "image0": str(pair.image0),
        "image1": str(pair.image1),
        "K0": pair.K0,
        "K1": pair.K1,
        "candidate": candidate.model_dump(mode="json"),
    }
    out = tool.run(tool.parse_input(raw), ctx)
    assert out.status == "ok" and out.verifier.startswith("geometric/")
    return max(out.e_R_hat, out.e_t_hat)


@pytest.mark.skipif(not packaged_model_path().is_file(), reason="no shipped geometric model")
def test_shipped_model_ranks_truth_above_a_perturbation_on_the_sample(sample_dir: Path) -> None:
    pair = load_dataset(sample_dir).pairs[3]
    assert pair.cam1_from_cam0 is not None
    tool, ctx = GeometricVerifierTool(), ToolContext()
    truth = pair.cam1_from_cam0
    wrong = RelativePose.from_Rt(
        perturb_rotation(truth.rotation, 8.0, np.random.default_rng(0)), truth.translation
    )
    scores = [
        _shipped_verdict(tool, pair, pose, ctx, estimator="xfeat", inliers=500)
        for pose in (truth, wrong)
    ]
    assert scores[0] < scores[1]


@pytest.mark.skipif(not packaged_model_path().is_file(), reason="no shipped geometric model")
def test_shipped_model_flags_a_confident_but_wrong_pose(sample_dir: Path) -> None:
    """Strong estimator signals must not vouch for a pose the profile's matches contradict: a
    model trained only on real candidates (where strong signals come with good poses) predicted
    about 4° for these 30°-off poses."""
    rng = np.random.default_rng(0)
    tool = GeometricVerifierTool()
    predicted = []
    for pair in load_dataset(sample_dir).pairs[:5]:
        assert pair.cam1_from_cam0 is not None
        truth = pair.cam1_from_cam0
        wrong = RelativePose.from_Rt(perturb_rotation(truth.rotation, 30.0, rng), truth.translation)
        predicted.append(
            _shipped_verdict(
                tool, pair, wrong, ToolContext(), estimator="aliked_lightglue_1024", inliers=600
            )
        )
    assert float(np.median(predicted)) > 10.0, predicted
