"""Scene-disjoint evaluation end to end on synthetic sets, tables and cached evidence."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import _verifier_scenes as scenes
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from poseagent.cli import main
from poseagent.ranking.data import PROFILES_FILE
from poseagent.tables.builder import write_table
from poseagent.tables.candidates import CANDIDATE_SCHEMA, candidate_row
from poseagent.tables.profiles import PROFILE_SCHEMA
from poseagent.verification.augment import perturb_direction, perturb_rotation
from poseagent.verification.dataset import (
    evaluation_candidates,
    load_verifier_data,
    training_candidates,
)
from poseagent.verification.evaluate import EvalConfig, grouped_folds, run_evaluation
from poseagent.verification.geometric_training import GeometricTrainConfig, build_features
from poseagent.verification.pair_cache import PairCache
from poseagent.verification.replay import REPLAY_DIR, GeometricReplay
from tools.core.candidate import PoseCandidate
from tools.core.dataset import Dataset
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose
from tools.profilers.schema import FEATURE_SCHEMA_VERSION
from tools.verifiers.features import FEATURE_NAMES


def test_grouped_folds_keep_groups_whole_and_balance_them() -> None:
    groups = {
        f"set/s{i}": [f"set/p{i}_{j}" for j in range(n)]
        for i, n in enumerate([40, 5, 5, 5, 30, 10])
    }
    weights = {g: len(keys) for g, keys in groups.items()}
    folds = grouped_folds(groups, weights, 3, seed=0)
    assert set(folds) == set(groups) and set(folds.values()) == {0, 1, 2}
    load = [sum(weights[g] for g, f in folds.items() if f == k) for k in range(3)]
    assert max(load) <= 40


def _synthetic_sets(root: Path, cache_root: Path) -> list[Dataset]:
    """Two sets, three scenes, two estimators: 'good' is accurate with few inliers, 'bad' is
    off by several degrees on half the pairs but always reports more inliers."""
    pair_cache = PairCache(cache_root)
    datasets = []
    seed = 0
    for name, scenes_in_set in (("set_a", ("s1", "s2")), ("set_b", ("s3",))):
        pairs, rows = [], []
        for scene_name in scenes_in_set:
            for _ in range(4):
                seed += 1
                scene = scenes.make_scene(seed)
                pair = ImagePair(
                    pair_id=f"p{seed}",
                    scene=scene_name,
                    image0=Path("a.png"),
                    image1=Path("b.png"),
                    K0=scene.K0.tolist(),
                    K1=scene.K1.tolist(),
                    cam1_from_cam0=RelativePose.from_Rt(scene.R, scene.t),
                )
                pair_cache.evidence_path(name, pair.pair_id).parent.mkdir(
                    parents=True, exist_ok=True
                )
                scenes.scene_evidence(scene, seed).save(
                    pair_cache.evidence_path(name, pair.pair_id)
                )
                rng = np.random.default_rng(seed)
                good = (perturb_rotation(scene.R, 0.1, rng), perturb_direction(scene.t, 1.0, rng))
                off = 8.0 if seed % 2 else 0.2
                bad = (perturb_rotation(scene.R, off, rng), perturb_direction(scene.t, off, rng))
                for estimator, (R, t), inliers in (("sift", good, 100), ("orb_teblid", bad, 300)):
                    candidate = PoseCandidate(
                        estimator=estimator,
                        status="ok",
                        cam1_from_cam0=RelativePose.from_Rt(R, t),
                        num_matches=400,
                        num_inliers=inliers,
                        inlier_ratio=inliers / 400,
                    )
                    rows.append(candidate_row(name, pair, candidate, "test"))
                failed = PoseCandidate(estimator="akaze", status="degenerate")
                rows.append(candidate_row(name, pair, failed, "test"))
                pairs.append(pair)
        write_table(
            rows,
            CANDIDATE_SCHEMA,
            root / name / "candidates.parquet",
            sort_key=lambda r: (r["pair_id"], r["estimator"]),
        )
        datasets.append(Dataset(name, root / name, tuple(pairs)))
    return datasets


def test_evaluation_reports_every_set_and_beats_inlier_counting(tmp_path: Path) -> None:
    tables, cache_root, out = tmp_path / "tables", tmp_path / "cache", tmp_path / "report"
    datasets = _synthetic_sets(tables, cache_root)
    config = EvalConfig(
        folds=3, geometric=GeometricTrainConfig(n_estimators=40, max_depth=4, synthetic_per_pair=20)
    )
    markdown = run_evaluation(datasets, tables, cache_root, out, config, progress=False, plot=False)
    report = json.loads((out / "report.json").read_text())
    assert report["coverage"] == {
        "set_a": {"pairs": 8, "candidates": 24, "scenes": 2},
        "set_b": {"pairs": 4, "candidates": 12, "scenes": 1},
    }
    # Scene-disjoint: each scene's pairs were scored by a model of another fold.
    assert len(set(report["fold_of_group"].values())) == 3
    pooled = report["results"]["pooled"]
    verifier = pooled["selection"]["verifier_only[geometric]"]
    inliers = pooled["selection"]["classical[most_inliers]"]
    assert verifier["maa@10"] > inliers["maa@10"]
    assert pooled["selection"]["oracle"]["maa@10"] >= verifier["maa@10"]
    assert pooled["regression"]["geometric"]["n"] == 2 * 12  # working candidates
    assert "| verifier_only[geometric] |" in markdown
    lines = (out / "predictions.csv").read_text().splitlines()
    assert len(lines) == 1 + 36  # every candidate, failures included


def test_training_and_evaluation_features_see_each_candidates_peers(tmp_path: Path) -> None:
    """The peer features are computed from the peers each candidate was drawn with: in
    evaluation every other working candidate of the pair, in training a random subset."""
    tables, cache_root = tmp_path / "tables", tmp_path / "cache"
    datasets = _synthetic_sets(tables, cache_root)
    data = load_verifier_data(datasets, tables)
    pair_cache = PairCache(cache_root)
    peers_n = FEATURE_NAMES.index("peers_n")
    evaluated, _ = build_features(data, evaluation_candidates(data, sorted(data.table)), pair_cache)
    assert np.all(evaluated.X[:, peers_n] == 1.0)  # two working candidates per pair
    assert np.isfinite(evaluated.X[:, FEATURE_NAMES.index("peers_min_dmax_deg")]).all()
    candidates = training_candidates(data, sorted(data.table), seed=0)
    trained, _ = build_features(data, candidates, pair_cache)
    by_pair: dict[str, list[float]] = {}
    for c in candidates:
        by_pair.setdefault(c.pair_key, []).append(float(len(c.peers)))
    expected = [n for key in sorted(by_pair) for n in by_pair[key]]
    assert trained.X[:, peers_n].tolist() == expected
    assert len(set(expected)) > 1


def test_replay_predicts_each_route_step_with_only_the_earlier_candidates(tmp_path: Path) -> None:
    tables, cache_root, out = tmp_path / "tables", tmp_path / "cache", tmp_path / "report"
    datasets = _synthetic_sets(tables, cache_root)
    config = EvalConfig(
        folds=3, geometric=GeometricTrainConfig(n_estimators=40, max_depth=4, synthetic_per_pair=20)
    )
    run_evaluation(datasets, tables, cache_root, out, config, progress=False, plot=False)
    replay = GeometricReplay.load(out / REPLAY_DIR)
    with (out / "predictions.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    static = {
        (r["pair"], r["estimator"]): (float(r["geometric_e_R_hat"]), float(r["geometric_e_t_hat"]))
        for r in rows
        if r["geometric_e_R_hat"]
    }
    keys = sorted({r["pair"] for r in rows})
    estimators = ["akaze", "orb_teblid", "sift"]
    ok = np.array([[False, True, True]] * len(keys))
    forward = np.array([[0, 1, 2]] * len(keys))
    pred_R, pred_t = replay.route_predictions(keys, estimators, forward, ok)
    assert np.isinf(pred_R[:, 0]).all()  # akaze failed: never a prediction
    # The last working step knows every other candidate: the all-peers prediction.
    assert np.allclose(pred_R[:, 2], [static[(k, "sift")][0] for k in keys])
    assert np.allclose(pred_t[:, 2], [static[(k, "sift")][1] for k in keys])
    # orb_teblid first runs alone: peers_n = 0 in its features, unlike the all-peers row.
    alone_R, _ = replay.route_predictions(keys, estimators, forward[:, [1, 2, 0]], ok)
    assert np.allclose(alone_R[:, 0], pred_R[:, 1])
    backward_R, _ = replay.route_predictions(keys, estimators, forward[:, [2, 1, 0]], ok)
    assert np.allclose(backward_R[:, 1], [static[(k, "orb_teblid")][0] for k in keys])
    assert not np.allclose(backward_R[:, 1], alone_R[:, 0])
    with pytest.raises(KeyError, match="no verifier replay row"):
        replay.route_predictions(["set_a/nope"], estimators, forward[:1], ok[:1])


def _write_profiles(tables: Path, datasets: list[Dataset]) -> None:
    """Profile tables (no features measured) so the ranker side of ``poseagent eval`` runs."""
    for dataset in datasets:
        rows = [
            {
                "dataset": dataset.name,
                "scene": pair.scene,
                "pair_id": pair.pair_id,
                "schema_version": FEATURE_SCHEMA_VERSION,
                "tool_status": json.dumps({}),
                "reasons": json.dumps({}),
            }
            for pair in dataset.pairs
        ]
        pq.write_table(
            pa.Table.from_pylist(rows, schema=PROFILE_SCHEMA), tables / dataset.name / PROFILES_FILE
        )


def test_poseagent_eval_replays_the_verifier_it_finds_beside_the_predictions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tables, cache_root, out = tmp_path / "tables", tmp_path / "cache", tmp_path / "report"
    datasets = _synthetic_sets(tables, cache_root)
    _write_profiles(tables, datasets)
    config = EvalConfig(
        folds=3, geometric=GeometricTrainConfig(n_estimators=40, max_depth=4, synthetic_per_pair=20)
    )
    run_evaluation(datasets, tables, cache_root, out, config, progress=False, plot=False)
    predictions = str(out / "predictions.csv")
    common = ["eval", "--tables", str(tables), "--predictions", predictions, "--folds", "3"]
    assert main([*common, "--out", str(tmp_path / "eval")]) == 0
    replayed = (tmp_path / "eval" / "report.md").read_text()
    assert "as in the agent (replay from" in replayed
    # Every pair has a failed akaze row, which has no prediction and needs none.
    assert "Pairs scored: 12 of 12" in replayed
    assert main([*common, "--out", str(tmp_path / "static"), "--no-replay"]) == 0
    static = (tmp_path / "static" / "report.md").read_text()
    assert "no step replay given" in static
    (out / REPLAY_DIR / "replay.json").write_text(json.dumps({"format": "other"}))
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "bad")]) == 2
    assert "expected poseagent-geometric-replay/1" in capsys.readouterr().err


def test_evaluation_needs_tables(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no candidate table"):
        run_evaluation(
            [Dataset("x", tmp_path, ())],
            tmp_path,
            tmp_path,
            tmp_path / "o",
            EvalConfig(),
            progress=False,
        )
