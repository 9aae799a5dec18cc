from pathlib import Path

import numpy as np

from policies.fallback import FallbackConfig
from poseagent.evaluation.policy_eval import PolicyInputs
from poseagent.evaluation.report import render


def test_report_renders_every_section_and_figure(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pairs, estimators = 30, 4
    errors = rng.uniform(0.1, 30.0, size=(pairs, estimators))
    inputs = PolicyInputs(
        estimators=[f"e{i}" for i in range(estimators)],
        errors=errors,
        ok=np.ones((pairs, estimators), bool),
        pred_R=errors / 10,
        pred_t=errors / 2,
        seconds=np.ones((pairs, estimators)),
    )
    routes = np.argsort(errors + rng.normal(0, 5, size=errors.shape), axis=1)
    result = {
        "inputs": inputs,
        "learned": routes,
        "fixed": np.tile(np.arange(estimators), (pairs, 1)),
        "datasets": np.array(["s1"] * 15 + ["s2"] * 15),
        "folds": np.arange(pairs) % 3,
        "profile_seconds": np.full(pairs, 0.2),
        "scored": pairs,
        "usable": pairs,
    }
    text = render(result, FallbackConfig(), tmp_path)
    for section in (
        "## Main table",
        "## Model selection: s1",
        "## Model selection: pooled",
        "## Targets",
        "## Budget ablation",
        "## Threshold sweep",
        "## Policy parameters chosen on validation folds",
        "## Latency per module",
        "## Figures",
        "## Rank-k and Oracle@k",
    ):
        assert section in text
    assert "| profile (profile table) | 0.200 |" in text
    assert (tmp_path / "rank_oracle_curves.png").stat().st_size > 1000
    assert (tmp_path / "best_estimator_frequency.png").stat().st_size > 1000
    assert (tmp_path / "cumulative_errors.png").stat().st_size > 1000
    # the Oracle@N row is the per-pair minimum: its AUC bounds every other strategy's
    assert "Oracle@4" in text
