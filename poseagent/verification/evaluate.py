"""Scene-disjoint evaluation of the verifiers on the candidate tables (no estimator re-run).

Grouped K-fold over ``dataset/scene``: every pair is scored by a model trained on the other
folds, so no model ever saw the scene it scores. Per set and pooled:

- regression: MAE and median absolute error of ê_R, ê_t and max(ê_R, ê_t) against the true
  errors, over the working table candidates;
- selection among all candidates of a pair: Verifier-only (smallest predicted
  max(ê_R, ê_t)) against classical selection (most RANSAC inliers, highest inlier ratio), every
  standalone estimator and the oracle: AUC@5/10/20, mAA@10, median error (a pair whose
  candidates all failed scores 180°, never dropped);
- a calibration plot of predicted vs true errors.

Outputs in the report folder: ``report.json``, ``report.md``, ``predictions.csv`` (one row per
candidate with fold, true and predicted errors), ``calibration_<verifier>.png`` and, for the
geometric verifier, ``geometric_replay/`` (the fold models and candidate features with which
``poseagent eval`` replays the verifier step by step, see :mod:`poseagent.verification.replay`).
"""

from __future__ import annotations

import csv
import itertools
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from poseagent.verification.dataset import (
    TableCandidate,
    VerifierData,
    evaluation_candidates,
    load_verifier_data,
    training_candidates,
)
from poseagent.verification.geometric_training import (
    FeatureSet,
    GeometricTrainConfig,
    build_features,
    fit_geometric,
)
from poseagent.verification.pair_cache import PairCache
from poseagent.verification.replay import REPLAY_DIR, save_replay
from tools.core.dataset import Dataset
from tools.core.metrics import FAILURE_ERROR_DEG, summarize_errors
from tools.verifiers.geometric import GeometricModel


@dataclass(frozen=True)
class EvalConfig:
    """What ``poseagent verify eval`` runs."""

    folds: int = 5
    seed: int = 0
    verifiers: tuple[str, ...] = ("geometric",)
    geometric: GeometricTrainConfig = field(default_factory=GeometricTrainConfig)
    pvn_preset: str = "fold"
    pvn_steps: int | None = None


def grouped_folds(
    groups: dict[str, list[str]], weights: dict[str, int], k: int, seed: int
) -> dict[str, int]:
    """Assign whole groups to ``k`` folds, balancing ``weights`` (evaluated pairs per group).

    Largest groups first into the currently lightest fold (ties by a seeded shuffle), so one
    huge single-scene set cannot leave another fold empty when avoidable.
    """
    names = sorted(groups)
    order = np.random.default_rng(seed).permutation(len(names))
    shuffled = [names[i] for i in order]
    shuffled.sort(key=lambda g: -weights.get(g, 0))
    load = [0] * k
    assignment = {}
    for name in shuffled:
        fold = int(np.argmin(load))
        assignment[name] = fold
        load[fold] += max(1, weights.get(name, 0))
    return assignment


@dataclass
class CandidatePrediction:
    """One table candidate of an evaluated pair with its verifiers' predictions."""

    pair_key: str
    dataset: str
    fold: int
    row: TableCandidate
    predicted: dict[str, tuple[float, float]] = field(default_factory=dict)


@dataclass
class GeometricFolds:
    """Out-of-fold geometric predictions and what a step-by-step replay needs."""

    predictions: dict[tuple[str, int], tuple[float, float]]
    """(pair key, index among the pair's working table rows) → (ê_R, ê_t), all peers known."""
    models: dict[int, GeometricModel]
    test_set: FeatureSet
    folds: np.ndarray
    poses: list[tuple[np.ndarray, np.ndarray]]

    def save_replay(self, out: Path) -> None:
        save_replay(
            out,
            self.models,
            self.test_set.pair_keys.tolist(),
            self.test_set.estimators.tolist(),
            self.folds.tolist(),
            self.test_set.X,
            np.array([R for R, _ in self.poses]).reshape(-1, 3, 3),
            np.array([t for _, t in self.poses]).reshape(-1, 3),
        )


def _geometric_predictions(
    data: VerifierData,
    fold_of: dict[str, int],
    folds: int,
    pair_cache: PairCache,
    config: GeometricTrainConfig,
    progress: bool,
) -> GeometricFolds:
    """Fold models' predictions of every working table candidate.

    Models train on table candidates, plus augmented ones if configured (peers: random subsets,
    as in a run); the evaluated rows are the table candidates with every other candidate of the
    pair as peers.
    """
    candidates = training_candidates(data, sorted(data.pairs), config.augment(), config.seed)
    features, _ = build_features(data, candidates, pair_cache, progress=progress)
    evaluated = evaluation_candidates(data, sorted(data.table))
    test_set, missing = build_features(data, evaluated, pair_cache)
    without_evidence = set(missing)
    poses = [(c.R, c.t) for c in evaluated if c.pair_key not in without_evidence]
    assert len(poses) == len(test_set.X)  # build_features keeps the candidates' order
    train_folds = np.array([fold_of[key] for key in features.pair_keys])
    test_folds = np.array([fold_of[key] for key in test_set.pair_keys], dtype=int)
    # Rows of one pair keep the table's order (evaluation_candidates emits them in it).
    index_in_pair = np.zeros(len(test_set.X), dtype=int)
    counter: dict[str, int] = {}
    for i, key in enumerate(test_set.pair_keys):
        index_in_pair[i] = counter.get(key, 0)
        counter[key] = int(index_in_pair[i]) + 1
    out: dict[tuple[str, int], tuple[float, float]] = {}
    models = {}
    for fold in range(folds):
        test = test_folds == fold
        if not test.any():
            continue
        model = fit_geometric(_rows(features, train_folds != fold), config)
        models[fold] = model
        e_R, e_t = model.predict(test_set.X[test])
        for row, r, t in zip(np.flatnonzero(test), e_R, e_t, strict=True):
            out[(str(test_set.pair_keys[row]), int(index_in_pair[row]))] = (float(r), float(t))
    return GeometricFolds(out, models, test_set, test_folds, poses)


def _rows(features: FeatureSet, mask: np.ndarray) -> FeatureSet:
    return FeatureSet(
        features.X[mask],
        features.e_R[mask],
        features.e_t[mask],
        features.kinds[mask],
        features.pair_keys[mask],
        features.estimators[mask],
    )


def _pvn_predictions(
    data: VerifierData,
    fold_of: dict[str, int],
    folds: int,
    pair_cache: PairCache,
    config: EvalConfig,
    progress: bool,
) -> dict[tuple[str, int], tuple[float, float]]:
    """The same map for the PVN, one short training run per fold."""
    from poseagent.verification.pvn_training import (
        PVNTrainConfig,
        load_pvn_data,
        predict_items,
        train_pvn,
    )

    train_config = PVNTrainConfig.preset(config.pvn_preset)
    if config.pvn_steps is not None:
        train_config = train_config.model_copy(update={"steps": config.pvn_steps})
    train_config = train_config.model_copy(update={"seed": config.seed})
    pvn_data, _ = load_pvn_data(data, pair_cache, train_config.model)
    fold_array = np.array([fold_of[key] for key in pvn_data.keys])
    out: dict[tuple[str, int], tuple[float, float]] = {}
    for fold in range(folds):
        test_pairs = [int(i) for i in np.flatnonzero(fold_array == fold) if pvn_data.table[i]]
        if not test_pairs:
            continue
        result = train_pvn(
            pvn_data,
            np.flatnonzero(fold_array != fold),
            np.zeros(0, int),
            train_config,
            progress=progress,
        )
        items = [(i, R, t, e_R, e_t) for i in test_pairs for R, t, e_R, e_t in pvn_data.table[i]]
        predicted = predict_items(result.model, pvn_data, items)
        position: dict[int, int] = {}
        for (i, *_), (r, t) in zip(items, predicted, strict=True):
            index = position.get(i, 0)
            position[i] = index + 1
            out[(pvn_data.keys[i], index)] = (float(r), float(t))
    return out


def regression_metrics(true: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    """MAE and median absolute error, degrees, for rotation, translation and their max.

    Args:
        true, predicted: (N, 2) (e_R, e_t) degrees.
    """
    out: dict[str, float] = {"n": float(len(true))}
    if len(true) == 0:
        return out
    for name, t, p in (
        ("R", true[:, 0], predicted[:, 0]),
        ("t", true[:, 1], predicted[:, 1]),
        ("max", true.max(axis=1), predicted.max(axis=1)),
    ):
        error = np.abs(p - t)
        out[f"mae_{name}"] = float(error.mean())
        out[f"median_ae_{name}"] = float(np.median(error))
    # Rank agreement matters more than calibration for selection.
    from scipy.stats import spearmanr

    out["spearman_max"] = float(spearmanr(predicted.max(axis=1), true.max(axis=1))[0])
    return out


Selector = Callable[[list[CandidatePrediction]], CandidatePrediction | None]


def _best(key: Callable[[CandidatePrediction], float]) -> Selector:
    def select(candidates: list[CandidatePrediction]) -> CandidatePrediction | None:
        working = [c for c in candidates if c.row.ok]
        return min(working, key=key) if working else None

    return select


def _predicted_max(verifier: str) -> Callable[[CandidatePrediction], float]:
    def score(c: CandidatePrediction) -> float:
        return max(c.predicted[verifier]) if verifier in c.predicted else float("inf")

    return score


def _standalone(estimator: str) -> Selector:
    def select(candidates: list[CandidatePrediction]) -> CandidatePrediction | None:
        return next((c for c in candidates if c.row.estimator == estimator and c.row.ok), None)

    return select


def selectors(verifiers: Sequence[str], estimators: Sequence[str]) -> dict[str, Selector]:
    """Selection rules by name: verifiers, classical signals, standalone estimators, oracle."""
    rules: dict[str, Selector] = {}
    for name in verifiers:
        rules[f"verifier_only[{name}]"] = _best(_predicted_max(name))
    rules["classical[most_inliers]"] = _best(lambda c: -float(c.row.signals.num_inliers or 0))
    rules["classical[inlier_ratio]"] = _best(lambda c: -(c.row.signals.inlier_ratio or 0.0))
    for estimator in estimators:
        rules[f"estimator[{estimator}]"] = _standalone(estimator)
    rules["oracle"] = _best(lambda c: c.row.e_max)
    return rules


def selection_metrics(
    by_pair: dict[str, list[CandidatePrediction]], rule: Selector
) -> dict[str, float]:
    errors = []
    for candidates in by_pair.values():
        chosen = rule(candidates)
        errors.append(FAILURE_ERROR_DEG if chosen is None else chosen.row.e_max)
    return summarize_errors(errors)


def plot_calibration(predictions: Sequence[CandidatePrediction], verifier: str, path: Path) -> None:
    """Predicted vs true errors (log-log scatter, binned medians, y = x), Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [p for p in predictions if p.row.ok and verifier in p.predicted]
    figure, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for axis, index, label in ((axes[0], 0, "rotation e_R"), (axes[1], 1, "translation e_t")):
        true = np.array([(p.row.e_R, p.row.e_t)[index] for p in rows]) + 1e-2
        predicted = np.array([p.predicted[verifier][index] for p in rows]) + 1e-2
        axis.scatter(true, predicted, s=4, alpha=0.3)
        if len(true):
            edges = np.logspace(-2, np.log10(180), 16)
            centres, medians = [], []
            for low, high in itertools.pairwise(edges):
                inside = (true >= low) & (true < high)
                if inside.sum() >= 5:
                    centres.append(np.sqrt(low * high))
                    medians.append(np.median(predicted[inside]))
            axis.plot(centres, medians, "r-o", ms=3, label="median prediction per bin")
        axis.plot([1e-2, 180], [1e-2, 180], "k--", lw=1, label="y = x")
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel(f"true {label} (deg)")
        axis.set_ylabel(f"predicted {label} (deg)")
        axis.grid(alpha=0.3, which="both")
        axis.legend(fontsize=8)
    figure.suptitle(f"{verifier} verifier calibration (scene-disjoint folds, n={len(rows)})")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def _markdown(report: dict[str, Any]) -> str:
    lines = [
        f"# Verifier evaluation ({report['folds']} scene-disjoint folds)",
        "",
        f"Command: `{report['command']}`",
        "",
    ]
    lines += [
        "## Pairs covered",
        "",
        "| set | pairs with candidates | candidates | scenes |",
        "|---|---:|---:|---:|",
    ]
    for name, cover in report["coverage"].items():
        lines.append(f"| {name} | {cover['pairs']} | {cover['candidates']} | {cover['scenes']} |")
    for scope, block in report["results"].items():
        lines += [
            "",
            f"## {scope}",
            "",
            "Regression (working candidates, degrees):",
            "",
            "| verifier | n | MAE R | med R | MAE t | med t | MAE max | med max | Spearman max |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for verifier, m in block["regression"].items():
            if "mae_R" not in m:
                continue
            lines.append(
                f"| {verifier} | {int(m['n'])} | {m['mae_R']:.2f} | {m['median_ae_R']:.2f} | "
                f"{m['mae_t']:.2f} | {m['median_ae_t']:.2f} | {m['mae_max']:.2f} | "
                f"{m['median_ae_max']:.2f} | {m['spearman_max']:.3f} |"
            )
        lines += [
            "",
            "Selection among all candidates of a pair:",
            "",
            "| rule | pairs | mAA@10 | AUC@5 | AUC@10 | AUC@20 | median (deg) |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for rule, s in block["selection"].items():
            lines.append(
                f"| {rule} | {int(s['n'])} | {s['maa@10']:.3f} | {s['auc@5']:.3f} | "
                f"{s['auc@10']:.3f} | {s['auc@20']:.3f} | {s['median_error']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def run_evaluation(
    datasets: Sequence[Dataset],
    tables: Path,
    cache_root: Path,
    out: Path,
    config: EvalConfig,
    *,
    progress: bool = True,
    command: str = "poseagent verify eval",
    plot: bool = True,
) -> str:
    """Evaluate, write the report folder, return the Markdown report (``plot=False`` skips
    the calibration PNGs, e.g. in tests where importing matplotlib dominates)."""
    start = time.perf_counter()
    data = load_verifier_data(datasets, tables)
    evaluated = sorted(key for key, rows in data.table.items() if rows)
    if not evaluated:
        raise ValueError(f"no candidate table with ground truth under {tables}")
    pair_cache = PairCache(cache_root)
    groups = data.groups()
    weights = {g: sum(1 for k in keys if k in data.table) for g, keys in groups.items()}
    assignment = grouped_folds(groups, weights, config.folds, config.seed)
    fold_of = {key: assignment[data.pairs[key].group] for key in data.pairs}

    maps: dict[str, dict[tuple[str, int], tuple[float, float]]] = {}
    geometric_folds = None
    for verifier in config.verifiers:
        if verifier == "geometric":
            geometric_folds = _geometric_predictions(
                data, fold_of, config.folds, pair_cache, config.geometric, progress
            )
            maps[verifier] = geometric_folds.predictions
        elif verifier == "pvn":
            maps[verifier] = _pvn_predictions(
                data, fold_of, config.folds, pair_cache, config, progress
            )
        else:
            raise ValueError(f"unknown verifier '{verifier}' (known: geometric, pvn)")

    by_pair: dict[str, list[CandidatePrediction]] = {}
    for key in evaluated:
        record = data.pairs[key]
        working_index = 0
        for row in data.table[key]:
            prediction = CandidatePrediction(key, record.dataset, fold_of[key], row)
            if row.ok:
                for verifier, values in maps.items():
                    if (key, working_index) in values:
                        prediction.predicted[verifier] = values[(key, working_index)]
                working_index += 1
            by_pair.setdefault(key, []).append(prediction)
    # A pair without cached evidence has no predictions: it cannot be scored fairly.
    scored = {
        k: v
        for k, v in by_pair.items()
        if all(all(n in c.predicted for n in config.verifiers) for c in v if c.row.ok)
    }
    estimators = sorted({c.row.estimator for cs in scored.values() for c in cs})
    rules = selectors(config.verifiers, estimators)

    def block(pairs: dict[str, list[CandidatePrediction]]) -> dict[str, Any]:
        rows = [c for cs in pairs.values() for c in cs if c.row.ok]
        regression = {}
        for verifier in config.verifiers:
            true = np.array([(c.row.e_R, c.row.e_t) for c in rows]).reshape(-1, 2)
            predicted = np.array([c.predicted[verifier] for c in rows]).reshape(-1, 2)
            regression[verifier] = regression_metrics(true, predicted)
        present = {c.row.estimator for cs in pairs.values() for c in cs}
        selection = {
            name: selection_metrics(pairs, rule)
            for name, rule in rules.items()
            if not name.startswith("estimator[") or name[10:-1] in present
        }
        return {"regression": regression, "selection": selection}

    sets = sorted({scored[k][0].dataset for k in scored})
    results = {"pooled": block(scored)}
    for name in sets:
        results[name] = block({k: v for k, v in scored.items() if v[0].dataset == name})
    coverage = {
        name: {
            "pairs": sum(1 for v in scored.values() if v[0].dataset == name),
            "candidates": sum(len(v) for v in scored.values() if v[0].dataset == name),
            "scenes": len({data.pairs[k].group for k, v in scored.items() if v[0].dataset == name}),
        }
        for name in sets
    }
    report = {
        "command": command,
        "folds": config.folds,
        "seed": config.seed,
        "verifiers": list(config.verifiers),
        "coverage": coverage,
        "pairs_without_evidence": len(by_pair) - len(scored),
        "fold_of_group": assignment,
        "results": results,
        "seconds": round(time.perf_counter() - start, 1),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    markdown = _markdown(report)
    (out / "report.md").write_text(markdown)
    with (out / "predictions.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "pair",
                "dataset",
                "fold",
                "estimator",
                "status",
                "num_inliers",
                "inlier_ratio",
                "e_R",
                "e_t",
                *[f"{v}_{e}" for v in config.verifiers for e in ("e_R_hat", "e_t_hat")],
            ]
        )
        for key, candidates in scored.items():
            for c in candidates:
                writer.writerow(
                    [
                        key,
                        c.dataset,
                        c.fold,
                        c.row.estimator,
                        c.row.status,
                        c.row.signals.num_inliers,
                        c.row.signals.inlier_ratio,
                        c.row.e_R,
                        c.row.e_t,
                        *[x for v in config.verifiers for x in c.predicted.get(v, (None, None))],
                    ]
                )
    if geometric_folds is not None:
        geometric_folds.save_replay(out / REPLAY_DIR)
    for verifier in config.verifiers if plot else ():
        plot_calibration(
            [c for cs in scored.values() for c in cs], verifier, out / f"calibration_{verifier}.png"
        )
    return markdown
