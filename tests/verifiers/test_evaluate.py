"""Scene-disjoint evaluation end to end on synthetic sets, tables and cached evidence."""

from __future__ import annotations

import json
from pathlib import Path

import _verifier_scenes as scenes
import numpy as np
import pytest

from poseagent.tables.builder import write_table
from poseagent.tables.candidates import CANDIDATE_SCHEMA, candidate_row
from poseagent.verification.augment import perturb_direction, perturb_rotation
from poseagent.verification.evaluate import EvalConfig, grouped_folds, run_evaluation
from poseagent.verification.geometric_training import GeometricTrainConfig
from poseagent.verification.pair_cache import PairCache
from tools.core.candidate import PoseCandidate
from tools.core.dataset import Dataset
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose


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
