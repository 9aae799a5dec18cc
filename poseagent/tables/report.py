"""Per-estimator figures computed from committed candidate tables (no estimator re-run).

For each set (and pooled): AUC@5/10/20, failure rate and median seconds per pair of every
estimator, the oracle (best estimator per pair), the fraction of pairs each estimator wins, and
the oracle's gain over the best single estimator. Only pairs on which every listed estimator has a
row are compared, so a partially built table is still read fairly.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from poseagent.tables.builder import read_table
from poseagent.tables.candidates import row_error
from poseagent.tables.journal import Row
from tools.core.metrics import pose_auc

CANDIDATES_FILE = "candidates.parquet"


@dataclass(frozen=True)
class EstimatorFigures:
    name: str
    auc: tuple[float, float, float]
    failure_rate: float
    median_s: float
    win_fraction: float


@dataclass(frozen=True)
class SetFigures:
    dataset: str
    pairs: int
    pairs_in_set: int
    estimators: list[EstimatorFigures]
    oracle_auc: tuple[float, float, float]

    @property
    def best_single(self) -> EstimatorFigures:
        return max(self.estimators, key=lambda e: e.auc[0])

    @property
    def oracle_gain_auc5(self) -> float:
        return 100.0 * (self.oracle_auc[0] - self.best_single.auc[0])


def complete_pairs(rows: Sequence[Row], estimators: Sequence[str]) -> dict[str, dict[str, Row]]:
    """pair_id → estimator → row, for pairs that have a row for every estimator."""
    by_pair: dict[str, dict[str, Row]] = defaultdict(dict)
    for row in rows:
        by_pair[row["pair_id"]][row["estimator"]] = row
    return {p: r for p, r in by_pair.items() if all(name in r for name in estimators)}


def set_figures(
    dataset: str, rows: Sequence[Row], estimators: Sequence[str], pairs_in_set: int
) -> SetFigures:
    pairs = complete_pairs(rows, estimators)
    if not pairs:
        raise ValueError(f"{dataset}: no pair has a row for every estimator")
    errors = np.array([[row_error(pairs[p][name]) for name in estimators] for p in sorted(pairs)])
    best = errors.min(axis=1, keepdims=True)
    winners = errors == best
    wins = (winners / winners.sum(axis=1, keepdims=True)).sum(axis=0) / len(errors)
    figures = []
    for column, name in enumerate(estimators):
        selected = [pairs[p][name] for p in sorted(pairs)]
        auc5, auc10, auc20 = pose_auc(errors[:, column], (5.0, 10.0, 20.0))
        figures.append(
            EstimatorFigures(
                name=name,
                auc=(auc5, auc10, auc20),
                failure_rate=float(np.mean([r["status"] != "ok" for r in selected])),
                median_s=float(np.median([r["total_s"] for r in selected])),
                win_fraction=float(wins[column]),
            )
        )
    o5, o10, o20 = pose_auc(best[:, 0], (5.0, 10.0, 20.0))
    return SetFigures(dataset, len(pairs), pairs_in_set, figures, (o5, o10, o20))


def load_set_rows(tables: Path) -> dict[str, list[Row]]:
    """Set name → candidate rows, for every ``<tables>/<set>/candidates.parquet``."""
    return {
        path.parent.name: read_table(path) for path in sorted(tables.glob(f"*/{CANDIDATES_FILE}"))
    }


def render_markdown(figures: Sequence[SetFigures]) -> str:
    lines: list[str] = []
    for f in figures:
        best = f.best_single.name
        lines += [
            f"### {f.dataset} ({f.pairs} of {f.pairs_in_set} pairs)",
            "",
            "| estimator | AUC@5 | AUC@10 | AUC@20 | fail | median s/pair | wins |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for e in f.estimators:
            name = f"**{e.name}**" if e.name == best else e.name
            lines.append(
                f"| {name} | {e.auc[0]:.3f} | {e.auc[1]:.3f} | {e.auc[2]:.3f} | "
                f"{100 * e.failure_rate:.1f}% | {e.median_s:.2f} | "
                f"{100 * e.win_fraction:.1f}% |"
            )
        lines.append(
            f"| *oracle* | {f.oracle_auc[0]:.3f} | {f.oracle_auc[1]:.3f} | "
            f"{f.oracle_auc[2]:.3f} | | | |"
        )
        lines += [
            "",
            f"Oracle gain over the best single estimator ({best}): "
            f"{f.oracle_gain_auc5:+.1f} AUC@5 points.",
            "",
        ]
    return "\n".join(lines)
