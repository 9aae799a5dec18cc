"""The bundled TUM sample: the main estimators get an easy pair right with real weights."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.core.dataset import load_dataset
from tools.core.metrics import pose_errors
from tools.core.pair import ImagePair
from tools.estimators.registry import DEFAULT_ESTIMATORS, create_estimator

SAMPLE = Path(__file__).resolve().parents[2] / "poseagent" / "sample" / "tum_fr3_office_small"
# First pair: consecutive frames, 3.5° rotation, 0.14 m baseline.
EASY_PAIR = 0
# > 5 s per pair on a shared 2-core CPU (aliked_lightglue_1024 upscales these 640x480 frames).
SLOW = {"disk_lightglue", "aliked_lightglue_1024"}


@pytest.fixture(scope="module")
def easy_pair() -> ImagePair:
    if not (SAMPLE / "pairs.jsonl").is_file():
        pytest.skip(f"bundled sample missing: {SAMPLE}")
    return load_dataset(SAMPLE).pairs[EASY_PAIR]


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(name, marks=pytest.mark.slow) if name in SLOW else name
        for name in DEFAULT_ESTIMATORS
    ],
)
def test_easy_sample_pair_within_a_few_degrees(name: str, easy_pair: ImagePair) -> None:
    candidate = create_estimator(name).estimate_pair(easy_pair).candidate
    assert candidate.status == "ok", candidate.message
    assert easy_pair.cam1_from_cam0 is not None
    e_R, e_t = pose_errors(candidate.cam1_from_cam0, easy_pair.cam1_from_cam0)
    assert e_R < 1.0, e_R
    assert e_t < 6.0, e_t
