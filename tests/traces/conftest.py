"""Shared fixtures: real traces and a real candidate table from the bundled sample.

Runs the agent once per session (sift and orb_teblid, the geometric verifier, no profiling tool
to keep it fast): pair 0 with the default policy, pairs 1 and 2 with thresholds so tight that the
policy continues and falls back, so both kinds of decisions are covered.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.pose_agent import PoseAgent
from policies.fallback import FallbackConfig
from policies.fixed_order import FixedOrderPlanner
from poseagent.tables.builder import build_table
from poseagent.tables.candidates import CandidateJob
from tools.core.dataset import load_dataset
from tools.core.pair import ImagePair
from tools.verifiers.registry import create_verifier

ESTIMATORS = ["sift", "orb_teblid"]
TIGHT = FallbackConfig(tau_R=0.05, tau_t=0.5, K=4)
REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "traces" / "examples"


@pytest.fixture(scope="session")
def sample_pairs(sample_dir: Path) -> list[ImagePair]:
    return load_dataset(sample_dir).pairs[:3]


@pytest.fixture(scope="session")
def trace_dir(tmp_path_factory: pytest.TempPathFactory, sample_pairs: list[ImagePair]) -> Path:
    out = tmp_path_factory.mktemp("traces")
    verifier = create_verifier("geometric")
    for index, pair in enumerate(sample_pairs):
        agent = PoseAgent(
            FixedOrderPlanner(ESTIMATORS),
            ESTIMATORS,
            verify_tool=verifier,
            policy=FallbackConfig() if index == 0 else TIGHT,
        )
        agent.run(pair, trace_path=out / f"pair{index}.jsonl")
    return out


@pytest.fixture(scope="session")
def candidate_table(
    tmp_path_factory: pytest.TempPathFactory, sample_pairs: list[ImagePair]
) -> Path:
    path = tmp_path_factory.mktemp("tables") / "candidates.parquet"
    build_table(
        CandidateJob("tum_fr3_office_small", ESTIMATORS), sample_pairs, path, progress=False
    )
    return path
