"""``poseagent eval``: the evaluation report from the cached tables (markdown + PNG figures).

Protocol: grouped K-fold over ``dataset/scene`` keys. Every pair's route comes from a ranker
trained without its scene, and its verifier predictions from ``poseagent verify eval``'s
out-of-fold ``predictions.csv`` (also scene-disjoint). Only pairs with a candidate row, a profile
and a prediction for every estimator are scored, and the report says how many that is per set.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from policies.fallback import FallbackConfig
from poseagent.evaluation.policy_eval import (
    MAX_MEAN_EXECUTED,
    TAU_R_GRID,
    TAU_T_GRID,
    MemoStepPredictor,
    PolicyInputs,
    PolicyRuns,
    StrategyOutcome,
    choose_policy,
    fixed_choice,
    nested_policy_selection,
    oracle_at,
    policy_grid,
    predictions_matrix,
    run_policy,
    verifier_only,
)
from poseagent.ranking.data import load_tables
from poseagent.ranking.evaluate import out_of_fold_fixed_routes, out_of_fold_scores, scene_folds
from poseagent.ranking.metrics import routes_from_scores
from poseagent.ranking.train import RankerConfig
from poseagent.tables.builder import read_table
from poseagent.traces.tables import load_predictions
from poseagent.verification.replay import GeometricReplay
from tools.core.metrics import pose_auc

THRESHOLDS = (5.0, 10.0, 20.0)


def _auc(errors: np.ndarray) -> tuple[float, float, float]:
    a5, a10, a20 = pose_auc(errors, THRESHOLDS)
    return a5, a10, a20


def _runtime_and_status(
    root: Path, sets: Sequence[str]
) -> dict[tuple[str, str], tuple[bool, float]]:
    lookup: dict[tuple[str, str], tuple[bool, float]] = {}
    for name in sets:
        for row in read_table(root / name / "candidates.parquet"):
            key = (f"{name}/{row['pair_id']}", row["estimator"])
            lookup[key] = (row["status"] == "ok", float(row["total_s"] or 0.0))
    return lookup


def _profile_seconds(root: Path, sets: Sequence[str]) -> dict[str, float]:
    """``dataset/pair_id`` → the profile's wall time (seconds), from the profile tables."""
    lookup: dict[str, float] = {}
    for name in sets:
        path = root / name / "profiles.parquet"
        if not path.is_file():
            continue
        for row in read_table(path):
            if row.get("time_total_s") is not None:
                lookup[f"{name}/{row['pair_id']}"] = float(row["time_total_s"])
    return lookup


def build_inputs(
    tables: Path, predictions_csv: Path, n_folds: int = 5, replay: Path | None = None
) -> dict[str, Any]:
    """Everything the report needs, restricted to fully covered pairs.

    ``replay``: a ``poseagent verify eval`` geometric replay folder; with it the policy sees
    each route step's prediction made with only the candidates executed before it (as in the
    agent), without it the one made with all the pair's other candidates."""
    data, coverage = load_tables(tables)
    folds = scene_folds(data.scene_keys, n_folds)
    scores = out_of_fold_scores(data, folds, RankerConfig())
    learned = routes_from_scores(scores)
    fixed = out_of_fold_fixed_routes(data, folds)
    keys = [f"{d}/{p}" for d, p in zip(data.datasets, data.pair_ids, strict=True)]
    predictions = load_predictions(predictions_csv)
    pred_R, pred_t, have = predictions_matrix(keys, data.estimators, predictions)
    status = _runtime_and_status(tables, data.dataset_names)
    ok = np.array([[status.get((k, e), (False, 0.0))[0] for e in data.estimators] for k in keys])
    seconds = np.array(
        [[status.get((k, e), (False, 0.0))[1] for e in data.estimators] for k in keys]
    )
    # A failed candidate has no prediction and needs none (the policy never accepts it);
    # requiring one would drop exactly the hard pairs where some estimator fails.
    keep = np.flatnonzero((have | ~ok).all(axis=1))
    profile_s = _profile_seconds(tables, data.dataset_names)
    step_predictor = None
    if replay is not None:
        geometric = GeometricReplay.load(replay)
        kept_keys = [keys[i] for i in keep]
        kept_ok = ok[keep]

        def predict(rows: np.ndarray, routes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return geometric.route_predictions(
                [kept_keys[i] for i in rows], data.estimators, routes, kept_ok[rows]
            )

        step_predictor = MemoStepPredictor(predict)
    inputs = PolicyInputs(
        list(data.estimators),
        data.errors[keep],
        ok[keep],
        pred_R[keep],
        pred_t[keep],
        seconds[keep],
        step_predictor,
    )
    return {
        "inputs": inputs,
        "learned": learned[keep],
        "fixed": fixed[keep],
        "keys": [keys[i] for i in keep],  # "dataset/pair_id" per scored pair
        "datasets": np.array(data.datasets)[keep],
        "folds": folds[keep],
        "profile_seconds": np.array([profile_s.get(keys[i], np.nan) for i in keep]),
        "coverage": coverage,
        "scored": int(keep.size),
        "replay": replay,
        "usable": data.n_pairs,
    }


def strategies(
    inputs: PolicyInputs,
    learned: np.ndarray,
    fixed: np.ndarray,
    policy: FallbackConfig,
    runs: PolicyRuns | None = None,
) -> dict[str, StrategyOutcome]:
    """``runs``: memoised policy runs along ``learned`` (made here when not given)."""
    runs = runs or PolicyRuns(inputs, learned)
    n = len(inputs.estimators)
    out = {
        "Rank-1 (ranker only)": fixed_choice(inputs, learned, 1),
        "Rank-2": fixed_choice(inputs, learned, 2) if n > 1 else fixed_choice(inputs, learned, 1),
        "Verifier-only (run all)": verifier_only(inputs),
        "Fixed order + verifier": run_policy(inputs, fixed, policy),
        "**PoseAgent**": runs(policy),
        "Oracle@2": oracle_at(inputs, learned, min(2, n)),
        f"Oracle@{n}": oracle_at(inputs, learned, n),
    }
    return out


def _rows(outcomes: dict[str, StrategyOutcome], mask: np.ndarray) -> list[str]:
    lines = []
    for name, o in outcomes.items():
        a = _auc(o.errors[mask])
        lines.append(
            f"| {name} | {a[0]:.3f} | {a[1]:.3f} | {a[2]:.3f} | "
            f"{o.executed[mask].mean():.2f} | {o.seconds[mask].mean():.2f} |"
        )
    return lines


def render(result: dict[str, Any], policy: FallbackConfig, out_dir: Path) -> str:
    inputs: PolicyInputs = result["inputs"]
    learned, fixed, datasets = result["learned"], result["fixed"], result["datasets"]
    if result["scored"] == 0:
        raise ValueError(
            "no pair has candidates, a profile and verifier predictions for every working "
            "estimator: build the tables and run `poseagent verify eval` first"
        )
    sets = sorted(set(datasets.tolist()))
    groups = {**{s: datasets == s for s in sets}, "pooled": np.ones(len(datasets), bool)}
    runs = PolicyRuns(inputs, learned)  # the grid, the sweeps and the headline share runs
    outcomes = strategies(inputs, learned, fixed, policy, runs)
    lines = [
        "# PoseAgent evaluation",
        "",
        f"Policy: K={policy.K}, tau_R={policy.tau_R}°, tau_t={policy.tau_t}°. "
        f"Pairs scored: {result['scored']} of {result['usable']} with complete tables "
        "(scene-disjoint out-of-fold ranker and verifier).",
        "",
        _replay_note(result.get("replay")),
        "",
        "## Main table (AUC@5 / @10 / @20; best standalone in bold)",
        "",
    ]
    header = "| estimator | " + " | ".join(groups) + " |"
    lines += [header, "|---|" + "---:|" * len(groups)]
    best_by_group = {}
    for g, mask in groups.items():
        aucs = [_auc(inputs.errors[mask, e])[0] for e in range(len(inputs.estimators))]
        best_by_group[g] = int(np.argmax(aucs))
    for e, name in enumerate(inputs.estimators):
        cells = []
        for g, mask in groups.items():
            a = _auc(inputs.errors[mask, e])
            cell = f"{a[0]:.3f} / {a[1]:.3f} / {a[2]:.3f}"
            cells.append(f"**{cell}**" if best_by_group[g] == e else cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    agent = outcomes["**PoseAgent**"]
    cells = []
    for mask in groups.values():
        a = _auc(agent.errors[mask])
        cells.append(f"{a[0]:.3f} / {a[1]:.3f} / {a[2]:.3f}")
    lines += ["| **PoseAgent** | " + " | ".join(cells) + " |", ""]
    for g, mask in groups.items():
        lines += [
            f"## Model selection: {g} ({int(mask.sum())} pairs)",
            "",
            "| strategy | AUC@5 | AUC@10 | AUC@20 | estimators run | estimator s / pair |",
            "|---|---:|---:|---:|---:|---:|",
            *_rows(outcomes, mask),
            "",
        ]
    lines += _targets(inputs, outcomes, groups, best_by_group)
    lines += _policy_selection(runs, result["folds"], groups, best_by_group)
    lines += _ablations(runs, policy)
    lines += _latency(inputs, outcomes, result["profile_seconds"])
    lines += _figures(inputs, outcomes, groups, out_dir)
    lines += _rank_curves(inputs, learned, out_dir)
    return "\n".join(lines) + "\n"


def _targets(
    inputs: PolicyInputs,
    outcomes: dict[str, StrategyOutcome],
    groups: dict[str, np.ndarray],
    best: dict[str, int],
) -> list[str]:
    n = len(inputs.estimators)
    agent, vonly, oracle = (
        outcomes["**PoseAgent**"],
        outcomes["Verifier-only (run all)"],
        outcomes[f"Oracle@{n}"],
    )
    lines = [
        "## Targets",
        "",
        "| set | PoseAgent − best standalone (AUC@5 pts) | gap to Oracle@N "
        "closed | PoseAgent − Verifier-only | estimator time vs Verifier-only | "
        "estimators run |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for g, mask in groups.items():
        a = _auc(agent.errors[mask])[0]
        b = _auc(inputs.errors[mask, best[g]])[0]
        o = _auc(oracle.errors[mask])[0]
        v = _auc(vonly.errors[mask])[0]
        closed = (a - b) / (o - b) if o > b else float("nan")
        ratio = agent.seconds[mask].sum() / max(1e-9, vonly.seconds[mask].sum())
        lines.append(
            f"| {g} | {100 * (a - b):+.1f} | {100 * closed:.0f}% | {100 * (a - v):+.1f} "
            f"| {100 * ratio:.0f}% | {agent.executed[mask].mean():.2f} |"
        )
    return [*lines, ""]


def _policy_selection(
    runs: PolicyRuns,
    folds: np.ndarray,
    groups: dict[str, np.ndarray],
    best: dict[str, int],
) -> list[str]:
    """Choosing K, tau_R, tau_t on validation folds; the all-pairs choice is the default."""
    inputs, learned = runs.inputs, runs.routes
    grid = policy_grid()
    lines = [
        "## Policy parameters chosen on validation folds",
        "",
        f"Grid: K in 1..6 × tau_R × tau_t as in the sweep below ({len(grid)} points); "
        f"objective: AUC@5 with at most {MAX_MEAN_EXECUTED:g} estimators run per pair on "
        "average. Each fold's pairs run under the point chosen on the other folds (no "
        "parameter is tuned on the pairs it is scored on):",
        "",
        "| held-out fold | pairs | K | tau_R | tau_t |",
        "|---:|---:|---:|---:|---:|",
    ]
    if np.unique(folds).size < 2:
        return [*lines, "(needs at least two folds)", ""]
    nested, chosen = nested_policy_selection(inputs, learned, folds, grid, runs=runs)
    for fold, config in sorted(chosen.items()):
        lines.append(
            f"| {fold} | {int((folds == fold).sum())} | {config.K} | {config.tau_R:g}° "
            f"| {config.tau_t:g}° |"
        )
    lines += [
        "",
        "| set | PoseAgent (nested) AUC@5 | − best standalone (pts) | estimators run |",
        "|---|---:|---:|---:|",
    ]
    for g, mask in groups.items():
        a = _auc(nested.errors[mask])[0]
        b = _auc(inputs.errors[mask, best[g]])[0]
        lines.append(
            f"| {g} | {a:.3f} | {100 * (a - b):+.1f} | {nested.executed[mask].mean():.2f} |"
        )
    overall, auc5, executed = choose_policy(inputs, learned, grid, runs=runs)
    lines += [
        "",
        f"Chosen on all scored pairs (the recommended default): K={overall.K}, "
        f"tau_R={overall.tau_R:g}°, tau_t={overall.tau_t:g}° (in-sample AUC@5 {auc5:.3f}, "
        f"{executed:.2f} estimators per pair).",
        "",
    ]
    return lines


def _latency(
    inputs: PolicyInputs, outcomes: dict[str, StrategyOutcome], profile_seconds: np.ndarray
) -> list[str]:
    agent = outcomes["**PoseAgent**"]
    vonly = outcomes["Verifier-only (run all)"]
    have = np.isfinite(profile_seconds)
    profile = f"{np.median(profile_seconds[have]):.3f}" if have.any() else "n/a"
    per_estimator = ", ".join(
        f"{name} {np.median(inputs.seconds[:, e]):.3f}" for e, name in enumerate(inputs.estimators)
    )
    return [
        "## Latency per module (seconds per pair, median over scored pairs)",
        "",
        "| module | PoseAgent | Verifier-only (run all) |",
        "|---|---:|---:|",
        f"| profile (profile table) | {profile} | — |",
        f"| estimators, all that ran (candidate table) | {np.median(agent.seconds):.3f} "
        f"| {np.median(vonly.seconds):.3f} |",
        "",
        f"One run of each estimator (median s): {per_estimator}.",
        "",
        "Profile and estimator times are those recorded while the tables were built, so they "
        "include whatever else the machine ran then; quiet-machine timings are in BENCHMARKS.md. "
        "The ranker (under 1 ms a pair) and the verifier (milliseconds a candidate) are timed "
        "by `benchmarks/bench_ranker.py` and `benchmarks/bench_verifier.py` (BENCHMARKS.md).",
        "",
    ]


def _rank_curves(inputs: PolicyInputs, learned: np.ndarray, out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(inputs.estimators)
    ks = np.arange(1, n + 1)
    rank_k = [_auc(fixed_choice(inputs, learned, int(k)).errors)[0] for k in ks]
    oracle_k = [_auc(oracle_at(inputs, learned, int(k)).errors)[0] for k in ks]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(ks, rank_k, "o-", label="Rank-k (k-th of the route alone)")
    ax.plot(ks, oracle_k, "s-", label="Oracle@k (best of the first k)")
    ax.set_xlabel("k")
    ax.set_ylabel("pooled AUC@5")
    ax.legend(fontsize=7)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_dir / "rank_oracle_curves.png", dpi=100)
    plt.close(fig)
    return [
        "## Rank-k and Oracle@k (pooled AUC@5)",
        "",
        "| k | " + " | ".join(str(k) for k in ks) + " |",
        "|---|" + "---:|" * n,
        "| Rank-k | " + " | ".join(f"{a:.3f}" for a in rank_k) + " |",
        "| Oracle@k | " + " | ".join(f"{a:.3f}" for a in oracle_k) + " |",
        "",
        "![Rank-k and Oracle@k](rank_oracle_curves.png)",
        "",
    ]


def _ablations(runs: PolicyRuns, policy: FallbackConfig) -> list[str]:
    lines = [
        "## Budget ablation (pooled)",
        "",
        "| K | AUC@5 | AUC@10 | AUC@20 | estimators run |",
        "|---:|---:|---:|---:|---:|",
    ]
    for k in range(1, 7):
        o = runs(policy.model_copy(update={"K": k}))
        a = _auc(o.errors)
        lines.append(f"| {k} | {a[0]:.3f} | {a[1]:.3f} | {a[2]:.3f} | {o.executed.mean():.2f} |")
    lines += [
        "",
        "## Threshold sweep (pooled AUC@5, estimators run)",
        "",
        "| tau_R \\ tau_t | " + " | ".join(f"{t:g}°" for t in TAU_T_GRID) + " |",
        "|---:|" + "---:|" * len(TAU_T_GRID),
    ]
    for tau_r in TAU_R_GRID:
        cells = []
        for tau_t in TAU_T_GRID:
            o = runs(policy.model_copy(update={"tau_R": tau_r, "tau_t": tau_t}))
            cells.append(f"{_auc(o.errors)[0]:.3f} ({o.executed.mean():.1f})")
        lines.append(f"| {tau_r:g}° | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _figures(
    inputs: PolicyInputs,
    outcomes: dict[str, StrategyOutcome],
    groups: dict[str, np.ndarray],
    out_dir: Path,
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(1, len(groups))
    for i, (g, mask) in enumerate(groups.items()):
        errors = inputs.errors[mask]
        winners = errors == errors.min(axis=1, keepdims=True)
        share = (winners / winners.sum(axis=1, keepdims=True)).mean(axis=0)
        ax.bar(np.arange(len(inputs.estimators)) + i * width, share, width, label=g)
    ax.set_xticks(np.arange(len(inputs.estimators)) + 0.4 - width / 2)
    ax.set_xticklabels(inputs.estimators, rotation=30, ha="right")
    ax.set_ylabel("fraction of pairs won")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "best_estimator_frequency.png", dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    grid = np.linspace(0, 20, 201)
    pooled = groups["pooled"]
    for name, o in outcomes.items():
        ax.plot(grid, [(o.errors[pooled] < t).mean() for t in grid], label=name.strip("*"))
    ax.set_xlabel("pose error threshold (°)")
    ax.set_ylabel("fraction of pairs")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "cumulative_errors.png", dpi=100)
    plt.close(fig)
    return [
        "## Figures",
        "",
        "![best estimator frequency](best_estimator_frequency.png)",
        "",
        "![cumulative errors](cumulative_errors.png)",
        "",
    ]


def _replay_note(replay: Path | None) -> str:
    if replay is not None:
        return (
            "Verifier in the loop: each route step is predicted with only the candidates "
            f"executed before it as peers, as in the agent (replay from `{replay}`). "
            "Verifier-only uses the predictions made with all candidates known."
        )
    return (
        "Verifier in the loop: one prediction per candidate, made with all the pair's other "
        "candidates known (no step replay given). For a verifier that reads its peers this "
        "is optimistic about the policy; pass `--replay` for the agent's view."
    )


def write_report(
    tables: Path,
    predictions_csv: Path,
    out_dir: Path,
    policy: FallbackConfig,
    n_folds: int = 5,
    replay: Path | None = None,
) -> Path:
    result = build_inputs(tables, predictions_csv, n_folds, replay)
    text = render(result, policy, out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "report.md"
    path.write_text(text, encoding="utf-8")
    return path
