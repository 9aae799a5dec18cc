"""The evaluation's Markdown report, JSON results and Rank-k / Oracle@k plots."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from poseagent.ranking.evaluate import POOLED

LEVELS = ("auc@5", "auc@10", "auc@20")
PLOT_FILES = ("rank_curves.png", "rank_curves_per_set.png")


def _triplet(values: dict[str, float] | None) -> str:
    if values is None:
        return "–"
    return " / ".join(f"{values[level]:.3f}" for level in LEVELS)


def _num(value: float | None, digits: int = 3) -> str:
    return (
        "–"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else f"{value:.{digits}f}"
    )


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str = "l") -> list[str]:
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join([":---"] + ["---:"] * (len(header) - 1)) + "|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return [*lines, ""]


def _set_order(results: dict[str, Any]) -> list[str]:
    return [name for name in results["sets"] if name != POOLED] + [POOLED]


def markdown_report(results: dict[str, Any], command: str = "") -> str:
    """The report as Markdown (AUCs in [0, 1], written AUC@5 / AUC@10 / AUC@20)."""
    sets = _set_order(results)
    n = len(results["estimators"])
    out = ["# Ranking evaluation", ""]
    if command:
        out += [f"Command: `{command}`", ""]
    out += [
        f"Estimators (N = {n}): {', '.join(f'`{e}`' for e in results['estimators'])}.",
        "",
        "## Coverage",
        "",
        "Pairs usable for ranking need a profile row and ground-truth candidate rows for "
        "all N estimators (the tables may still be growing).",
        "",
    ]
    out += _table(
        [
            "set",
            "profiled",
            "in candidate table",
            "all N estimators",
            "no ground truth",
            "used",
            "scenes used",
        ],
        [
            [
                c["dataset"],
                str(c["profile_pairs"]),
                str(c["candidate_pairs"]),
                str(c["complete_pairs"]),
                str(c["without_ground_truth"]),
                str(c["used_pairs"]),
                str(len(c["scenes"])),
            ]
            for c in results["coverage"]
        ],
    )
    folds = results["folds"]
    out += [
        "## Protocol and definitions",
        "",
        f"- **Scene-disjoint grouped K-fold** over scene keys (`dataset/scene`), "
        f"{len(set(folds.values()))} folds: whole scenes are dealt to folds (largest first, to "
        "the fold with the fewest pairs), and every pair is scored by a ranker trained on the "
        "other folds, so no pair's scene (and, for single-scene sets such as KITTI or the TUM "
        "sequences, no pair's data set) was seen in training. The fixed order is the win-rate "
        "order (each set weighted equally) of the other folds. Random: a seeded permutation "
        "per pair id.",
        "- **Rank-k**: error of the route's k-th estimator alone. **Oracle@k**: best true error "
        "among the route's first k estimators (a perfect verifier with budget k); Oracle@1 = "
        "Rank-1, and **Oracle@N** (best of all N per pair) is the same for every route: the "
        "upper bound.",
        "- **Best standalone**: the single estimator with the best AUC@5 on that set, chosen in "
        "hindsight on the same pairs (the strongest possible fixed choice).",
        "- **NDCG@N**: relevance `N - rank` (ascending error, ties share the better rank), gain "
        "`2^rel - 1`; pairs whose estimators all tie (e.g. all failed) are left out.",
        "- AUC@5/10/20 in [0, 1]; failures count as 180°; pooled = all pairs of all sets together.",
        "",
    ]
    out += ["## Headline (out-of-fold; AUC@5 / AUC@10 / AUC@20)", ""]
    rows = []
    for name in sets:
        s = results["sets"][name]
        strat = s["strategies"]
        best = s["best_standalone"]
        learned = strat["learned"]["rank_k"][0]
        delta = learned["auc@5"] - s["standalone"][best]["auc@5"]
        rows.append(
            [
                name,
                str(s["pairs"]),
                f"`{best}` {_triplet(s['standalone'][best])}",
                _triplet(learned),
                f"{delta:+.3f}",
                _triplet(strat["fixed"]["rank_k"][0]),
                _triplet(strat["random"]["rank_k"][0]),
                _triplet(strat["learned"]["oracle_at_k"][1] if n > 1 else None),
                _triplet(strat["oracle"]["rank_k"][0]),
            ]
        )
    out += _table(
        [
            "set",
            "pairs",
            "best standalone",
            "learned Rank-1",
            "Δ AUC@5 vs best",
            "fixed Rank-1",
            "random Rank-1",
            "learned Oracle@2",
            "Oracle@N",
        ],
        rows,
    )
    out += ["NDCG@N (learned / fixed / random):", ""]
    out += _table(
        ["set", "learned", "fixed", "random", "pairs counted"],
        [
            [
                name,
                *(
                    _num(results["sets"][name]["strategies"][k]["ndcg"])
                    for k in ("learned", "fixed", "random")
                ),
                str(results["sets"][name]["strategies"]["learned"]["ndcg_pairs"]),
            ]
            for name in sets
        ],
    )
    out += ["## Standalone estimators (AUC@5 / AUC@10 / AUC@20)", ""]
    out += _table(
        ["estimator", *sets],
        [
            [f"`{e}`", *(_triplet(results["sets"][s]["standalone"][e]) for s in sets)]
            for e in results["estimators"]
        ],
    )
    out += [
        "## Rank-k and Oracle@k curves, pooled (AUC@5 / AUC@10 / AUC@20)",
        "",
        "Per-set curves are in `results.json` and `rank_curves_per_set.png`.",
        "",
    ]
    pooled = results["sets"][POOLED]["strategies"]
    out += _table(
        [
            "k",
            "learned Rank-k",
            "learned Oracle@k",
            "fixed Rank-k",
            "fixed Oracle@k",
            "random Oracle@k",
        ],
        [
            [
                str(k + 1),
                _triplet(pooled["learned"]["rank_k"][k]),
                _triplet(pooled["learned"]["oracle_at_k"][k]),
                _triplet(pooled["fixed"]["rank_k"][k]),
                _triplet(pooled["fixed"]["oracle_at_k"][k]),
                _triplet(pooled["random"]["oracle_at_k"][k]),
            ]
            for k in range(n)
        ],
    )
    if results.get("ablation"):
        groups = list(results["ablation"])
        out += [
            "## Profile-feature ablation (out-of-fold learned Rank-1, "
            "AUC@5 / AUC@10 / AUC@20; NDCG@N)",
            "",
        ]
        out += _table(
            ["set", *groups, *(f"NDCG {g}" for g in groups)],
            [
                [
                    name,
                    *(_triplet(results["ablation"][g][name]["rank_1"]) for g in groups),
                    *(_num(results["ablation"][g][name]["ndcg"]) for g in groups),
                ]
                for name in sets
            ],
        )
    if results.get("importance"):
        out += ["## Feature importance by group (share of total gain, ranker on all pairs)", ""]
        out += _table(
            ["group", "share"], [[g, f"{v:.3f}"] for g, v in results["importance"].items()]
        )
    out += ["## Win fraction (pairs each estimator wins; ties split)", ""]
    out += _table(
        ["estimator", *sets],
        [
            [f"`{e}`", *(f"{results['sets'][s]['win_fraction'][e]:.3f}" for s in sets)]
            for e in results["estimators"]
        ],
    )
    out += _split_section(results.get("split") or {})
    return "\n".join(out)


def _split_section(split: dict[str, Any]) -> list[str]:
    if not split:
        return []
    out = [
        "## Fixed scene-disjoint split (`scene_split`, seed 0, 60/20/20 of scene keys)",
        "",
        "The shipped model's configuration trained on the `train` scenes only. "
        + ", ".join(
            f"{part}: {split['pairs'][part]} pairs / {len(split['scenes'][part])} scenes"
            for part in ("train", "val", "test")
        )
        + ".",
        "",
    ]
    if split.get("note"):
        return [*out, split["note"], ""]
    out += [
        f"Best standalone on train: `{split['best_standalone_on_train']}`; fixed order: "
        + ", ".join(f"`{e}`" for e in split["fixed_order"])
        + ".",
        "",
    ]
    for part in ("val", "test"):
        per_set = split.get(part)
        if not per_set:
            out += [f"{part}: no pairs.", ""]
            continue
        out += [f"**{part}** (AUC@5 / AUC@10 / AUC@20):", ""]
        out += _table(
            [
                "set",
                "pairs",
                "learned Rank-1",
                "learned Oracle@2",
                "fixed Rank-1",
                "best standalone on train",
                "Oracle@N",
                "NDCG@N",
            ],
            [
                [
                    name,
                    str(v["pairs"]),
                    _triplet(v["learned_rank_1"]),
                    _triplet(v["learned_oracle_at_2"]),
                    _triplet(v["fixed_rank_1"]),
                    _triplet(v["best_standalone_on_train"]),
                    _triplet(v["oracle_at_n"]),
                    _num(v["ndcg"]),
                ]
                for name, v in per_set.items()
            ],
        )
    return out


def plot_curves(results: dict[str, Any], out_dir: Path) -> list[Path]:
    """``rank_curves.png`` (pooled, AUC@5/10/20) and ``rank_curves_per_set.png`` (AUC@5)."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on the build machines
    import matplotlib.pyplot as plt

    n = len(results["estimators"])
    ks = np.arange(1, n + 1)

    def draw(ax: Any, metrics: dict[str, Any], level: str, title: str) -> None:
        strat = metrics["strategies"]
        curve = {name: [m[level] for m in strat[name]["oracle_at_k"]] for name in strat}
        ax.plot(
            ks,
            [m[level] for m in strat["learned"]["rank_k"]],
            "o--",
            color="C0",
            mfc="none",  # hollow: tells Rank-k from Oracle@k at k = 1, where they coincide
            label="learned Rank-k",
        )
        ax.plot(ks, curve["learned"], "o-", color="C0", label="learned Oracle@k")
        ax.plot(ks, curve["fixed"], "s-", color="C1", label="fixed Oracle@k")
        ax.plot(ks, curve["random"], "^-", color="C2", alpha=0.7, label="random Oracle@k")
        ax.axhline(curve["oracle"][0], color="k", ls=":", label="Oracle@N")
        best = metrics["best_standalone"]
        ax.axhline(
            metrics["standalone"][best][level],
            color="C3",
            ls="-.",
            label=f"best standalone ({best})",
        )
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("k")
        ax.set_ylabel(level.upper())
        ax.set_xticks(ks)
        ax.grid(alpha=0.3)

    pooled = results["sets"][POOLED]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, level in zip(axes, LEVELS, strict=True):
        draw(ax, pooled, level, f"pooled ({pooled['pairs']} pairs): {level.upper()}")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    paths = [out_dir / PLOT_FILES[0], out_dir / PLOT_FILES[1]]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)

    names = _set_order(results)
    cols = 4
    rows = math.ceil(len(names) / cols)
    fig, grid = plt.subplots(rows, cols, figsize=(4 * cols, 3.4 * rows), squeeze=False)
    for ax, name in zip(grid.flat, names, strict=False):
        metrics = results["sets"][name]
        draw(ax, metrics, "auc@5", f"{name} ({metrics['pairs']} pairs)")
    for ax in list(grid.flat)[len(names) :]:
        ax.axis("off")
    grid.flat[0].legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)
    return paths


def write_report(results: dict[str, Any], out_dir: str | Path, command: str = "") -> list[Path]:
    """Write ``report.md``, ``results.json`` and the plots into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = out_dir / "report.md"
    report.write_text(markdown_report(results, command) + "\n", encoding="utf-8")
    data = out_dir / "results.json"
    data.write_text(json.dumps(results, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return [report, data, *plot_curves(results, out_dir)]
