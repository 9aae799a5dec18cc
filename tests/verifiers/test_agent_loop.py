"""The geometric verifier inside the PoseAgent loop: the planner's calls fit its schema, the
verifier reuses the profile's matches, and the policy decides on its predictions."""

from __future__ import annotations

from pathlib import Path

import _verifier_scenes as scenes
import numpy as np

from agents.pose_agent import PoseAgent
from agents.profiling_agent import ProfilePairTool, ProfilingAgent
from policies.fallback import FallbackConfig
from policies.fixed_order import FixedOrderPlanner
from poseagent.verification.augment import pair_rng, synthetic_candidates
from poseagent.verification.geometric_training import (
    FeatureSet,
    GeometricTrainConfig,
    fit_geometric,
)
from tools.core.dataset import load_dataset
from tools.verifiers.features import CandidateSignals, PreparedEvidence, candidate_features
from tools.verifiers.geometric import GeometricVerifierTool


def _small_model() -> GeometricVerifierTool:
    rows, e_R, e_t = [], [], []
    for seed in range(6):
        scene = scenes.make_scene(seed)
        prepared = PreparedEvidence.from_evidence(scenes.scene_evidence(scene), scene.K0, scene.K1)
        for c in synthetic_candidates(scene.R, scene.t, 30, pair_rng(str(seed), 0)):
            rows.append(candidate_features(prepared, c.R, c.t, CandidateSignals()))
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
    model = fit_geometric(features, GeometricTrainConfig(n_estimators=30, max_depth=4))
    return GeometricVerifierTool(model)


def test_agent_verifies_each_candidate_on_the_profile_matches(sample_dir: Path) -> None:
    pair = load_dataset(sample_dir).pairs[0]
    verifier = _small_model()
    # The profile only needs the matchers' groups here; the verifier reads their matches.
    profile = ProfilePairTool(ProfilingAgent(groups=["correspondence", "geometry"]))
    agent = PoseAgent(
        FixedOrderPlanner(["orb_teblid", "sift"]),
        ["orb_teblid", "sift"],
        profile_tool=profile,
        verify_tool=verifier,
        policy=FallbackConfig(tau_R=1e-6, tau_t=1e-6, K=2),
    )
    result = agent.run(pair)
    assert result.status == "ok"
    # Impossible thresholds: both estimators ran and both were verified.
    assert [e.estimator for e in result.executed] == ["orb_teblid", "sift"]
    assert all(e.e_R_hat is not None and e.e_t_hat is not None for e in result.executed)
    assert result.decision == "fallback"
    # The verifier's own XFeat profiler never loaded: it read the profile's matches.
    assert all(getattr(tool, "_model", None) is None for tool in verifier.profilers)
