"""Synthetic ranking data with a planted rule, and tiny Parquet tables in the real schemas.

The rule: estimator ``sift`` wins whenever feature ``RULE_FEATURE`` > 0, ``xfeat`` otherwise;
``akaze`` is always mediocre. Five other features are noise, the rest of the schema is NaN
(as for a profile whose tools were unavailable).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from poseagent.ranking.data import CANDIDATES_FILE, PROFILES_FILE, RankingData
from poseagent.ranking.train import RankerConfig
from poseagent.tables.candidates import CANDIDATE_SCHEMA
from poseagent.tables.profiles import PROFILE_SCHEMA
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names

ESTIMATORS = ["sift", "xfeat", "akaze"]
RULE_FEATURE = "orb_matches"  # in the "geometry" and "all" groups, not in "scene"
NOISE_FEATURES = ["sharpness_0", "brightness_mean_0", "orb_e_inlier_ratio", "flow_magnitude_median"]
SAMPLE_PROFILE = Path(__file__).parent / "data" / "sample_profile.json"
FAST = RankerConfig(n_jobs=1)
"""DESIGN.md's hyperparameters, one thread (the test machines are shared)."""


def planted(n_pairs: int, seed: int, dataset: str = "syn", scenes: int = 4) -> RankingData:
    names = feature_names("all")
    rng = np.random.default_rng(seed)
    features = np.full((n_pairs, len(names)), np.nan)
    rule = rng.normal(size=n_pairs)
    features[:, names.index(RULE_FEATURE)] = rule
    for name in NOISE_FEATURES:
        features[:, names.index(name)] = rng.normal(size=n_pairs)
    good, bad = rng.uniform(0.5, 3.0, n_pairs), rng.uniform(15.0, 40.0, n_pairs)
    errors = np.stack(
        [
            np.where(rule > 0, good, bad),
            np.where(rule > 0, bad, good),
            rng.uniform(6.0, 12.0, n_pairs),
        ],
        axis=1,
    )
    return RankingData(
        datasets=[dataset] * n_pairs,
        scenes=[f"scene{i % scenes}" for i in range(n_pairs)],
        pair_ids=[f"{dataset}_{seed}_{i:04d}" for i in range(n_pairs)],
        feature_names=names,
        features=features,
        estimators=list(ESTIMATORS),
        errors=errors,
    )


def write_tables(root: Path, data: RankingData, drop: int = 0) -> None:
    """``root/<set>/{profiles,candidates}.parquet`` of ``data``; the last ``drop`` pairs of each
    set lose their ``akaze`` row (an unfinished build)."""
    names = feature_names("all")
    for dataset in data.dataset_names:
        index = [i for i, d in enumerate(data.datasets) if d == dataset]
        profiles, candidates = [], []
        for position, i in enumerate(index):
            base = {"dataset": dataset, "scene": data.scenes[i], "pair_id": data.pair_ids[i]}
            features = {
                n: None if np.isnan(v) else float(v)
                for n, v in zip(names, data.features[i], strict=True)
            }
            profiles.append(
                {
                    **base,
                    "schema_version": FEATURE_SCHEMA_VERSION,
                    **features,
                    "tool_status": json.dumps({}),
                    "reasons": json.dumps({}),
                }
            )
            for n, estimator in enumerate(data.estimators):
                if estimator == "akaze" and position >= len(index) - drop:
                    continue
                error = float(data.errors[i, n])
                candidates.append(
                    {
                        **base,
                        "estimator": estimator,
                        "status": "ok",
                        "e_R": error,
                        "e_t": error,
                        "e_max": error,
                    }
                )
        folder = root / dataset
        folder.mkdir(parents=True, exist_ok=True)
        pq.write_table(
            pa.Table.from_pylist(profiles, schema=PROFILE_SCHEMA), folder / PROFILES_FILE
        )
        pq.write_table(
            pa.Table.from_pylist(candidates, schema=CANDIDATE_SCHEMA), folder / CANDIDATES_FILE
        )


@pytest.fixture(scope="session")
def train_data() -> RankingData:
    return planted(240, seed=1)


@pytest.fixture(scope="session")
def test_data() -> RankingData:
    return planted(200, seed=2)
