"""From Parquet tables to a trained model and an evaluation report, as the CLI runs them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from poseagent.cli import main
from poseagent.ranking.data import RankingData, TableError, estimator_order, load_tables
from poseagent.ranking.evaluate import POOLED, EvalConfig, evaluate
from poseagent.ranking.report import write_report
from tests.ranking.conftest import FAST, SAMPLE_PROFILE, planted, write_tables


def _two_sets() -> RankingData:
    a, b = (
        planted(90, seed=4, dataset="set_a", scenes=3),
        planted(60, seed=5, dataset="set_b", scenes=1),
    )
    return RankingData(
        datasets=a.datasets + b.datasets,
        scenes=a.scenes + b.scenes,
        pair_ids=a.pair_ids + b.pair_ids,
        feature_names=a.feature_names,
        features=np.vstack([a.features, b.features]),
        estimators=a.estimators,
        errors=np.vstack([a.errors, b.errors]),
    )


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tables")
    write_tables(root, _two_sets(), drop=5)
    return root


def test_load_tables_keeps_pairs_with_every_estimator(tables: Path) -> None:
    data, coverage = load_tables(tables)
    assert data.estimators == estimator_order({"sift", "xfeat", "akaze"})
    assert [(c.dataset, c.profile_pairs, c.complete_pairs, c.used_pairs) for c in coverage] == [
        ("set_a", 90, 85, 85),
        ("set_b", 60, 55, 55),
    ]
    assert data.n_pairs == 140 and data.pair_ids == sorted(data.pair_ids)
    assert np.isnan(data.features).any() and not np.isnan(data.errors).any()
    with pytest.raises(TableError, match="no tables folder"):
        load_tables(tables / "missing")


def test_evaluation_of_the_planted_rule(tables: Path, tmp_path: Path) -> None:
    data, coverage = load_tables(tables)
    results = evaluate(data, coverage, EvalConfig(folds=2, groups=("scene", "all"), ranker=FAST))
    pooled = results["sets"][POOLED]
    learned = pooled["strategies"]["learned"]
    best = pooled["best_standalone"]
    assert learned["rank_k"][0]["auc@10"] > pooled["standalone"][best]["auc@10"] + 0.2
    assert learned["ndcg"] > pooled["strategies"]["random"]["ndcg"]
    # Oracle@N is the same for every route and bounds everything.
    oracle_n = [
        results["sets"][POOLED]["strategies"][s]["oracle_at_k"][-1]["auc@5"]
        for s in ("learned", "fixed", "random", "oracle")
    ]
    assert max(oracle_n) == pytest.approx(min(oracle_n))
    # The rule feature is not among the "scene" features: that ablation must do worse.
    ablation = results["ablation"]
    assert (
        ablation["all"][POOLED]["rank_1"]["auc@10"] > ablation["scene"][POOLED]["rank_1"]["auc@10"]
    )
    folds = results["folds"]
    assert folds["set_b/scene0"] != folds["set_a/scene0"] or len(set(folds.values())) == 2
    paths = write_report(results, tmp_path / "report", command="poseagent rank eval")
    names = {p.name for p in paths}
    assert {"report.md", "results.json", "rank_curves.png", "rank_curves_per_set.png"} <= names
    report = (tmp_path / "report" / "report.md").read_text()
    assert "Oracle@k" in report and "| pooled |" in report
    assert json.loads((tmp_path / "report" / "results.json").read_text())["estimators"]


def test_cli_train_route_and_eval(
    tables: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model_dir = tmp_path / "models"
    assert main(["rank", "train", "--tables", str(tables), "--out", str(model_dir), "--quiet"]) == 0
    meta = json.loads((model_dir / "ranker.meta.json").read_text())
    assert meta["training"]["pairs"] == 140
    assert meta["training"]["pairs_per_set"] == {"set_a": 85, "set_b": 55}
    assert meta["hyperparameters"]["n_estimators"] == 300
    first = (model_dir / "ranker.json").read_bytes()
    assert main(["rank", "train", "--tables", str(tables), "--out", str(model_dir), "--quiet"]) == 0
    assert (model_dir / "ranker.json").read_bytes() == first  # deterministic
    capsys.readouterr()

    profile = tmp_path / "profile.json"
    profile.write_text(json.dumps({"orb_matches": 2.0}))
    assert (
        main(
            [
                "rank",
                "route",
                str(profile),
                "--model",
                str(model_dir),
                "--candidates",
                "akaze,xfeat,sift,orb_teblid",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["route"][0] == "sift" and out["route"][-1] == "orb_teblid"
    assert main(["rank", "route", str(profile), "--planner", "oracle"]) == 2
    assert "evaluation only" in capsys.readouterr().err
    assert main(["rank", "route", str(SAMPLE_PROFILE), "--planner", "random"]) == 0
    capsys.readouterr()
    old = tmp_path / "old_profile.json"
    old.write_text(json.dumps({"schema_version": 0, "features": {"orb_matches": 2.0}}))
    assert main(["rank", "route", str(old), "--model", str(model_dir)]) == 2
    assert "re-profile" in capsys.readouterr().err

    out_dir = tmp_path / "eval"
    assert (
        main(
            [
                "rank",
                "eval",
                "--tables",
                str(tables),
                "--out",
                str(out_dir),
                "--folds",
                "2",
                "--groups",
                "geometry,all",
                "--quiet",
            ]
        )
        == 0
    )
    assert (out_dir / "report.md").is_file() and (out_dir / "rank_curves.png").stat().st_size
    assert main(["rank", "eval", "--tables", str(tmp_path / "none"), "--out", str(out_dir)]) == 2
