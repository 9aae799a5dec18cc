"""Benchmark pose estimators: accuracy, speed, memory, oracle and per-pair wins.

For each data set and estimator, a fresh worker process runs the estimator on N pairs (evenly
spaced through ``pairs.jsonl``, so every scene is sampled) and appends one JSON line per pair to
a cache file; a fresh process per estimator makes its peak memory (``ru_maxrss`` above the
RSS before the model loads: model weights plus working memory) a clean measurement. Pairs
already in the cache under the same estimator configuration are skipped, so re-running after an
interruption or with one more estimator only computes what is missing.

The report, per set: AUC@5/10/20 (tools.core.metrics; a failure counts as 180°), failure rate,
median seconds per pair (models are loaded before the first pair and the first pair of each
worker, which pays for warm-up, is excluded), peak
memory, the fraction of pairs each estimator wins (lowest pose error; ties split), how many
pairs only it solves within 10°, and how much the oracle's AUC@5 drops without it — the
numbers used to choose the default set. Then the oracle (best estimator per pair).

Example (what BENCHMARKS.md reports)::

    .venv/bin/python benchmarks/bench_estimators.py \\
        --data ../shared/data/tum_fr3_office_small --data ../shared/data/strecha_mvs \\
        --data ../shared/data/sfm_museum_objects --pairs 20 --threads 1 \\
        --cache runs/bench_estimators.jsonl --markdown runs/bench_estimators.md
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tools.core.dataset import Dataset, load_dataset  # noqa: E402
from tools.core.metrics import FAILURE_ERROR_DEG, pose_auc, pose_errors  # noqa: E402
from tools.estimators.base import Estimator  # noqa: E402
from tools.estimators.registry import DEFAULT_ESTIMATORS, create_estimator  # noqa: E402

SOLVED_THRESHOLD_DEG = 10.0


def build_estimator(spec: str) -> Estimator[Any]:
    """A registry name, optionally with overrides to try a variant: ``name+key=json+key=json``
    (e.g. ``disk_lightglue+long_side=480``)."""
    name, *options = spec.split("+")
    overrides = {}
    for option in options:
        key, _, raw = option.partition("=")
        overrides[key] = json.loads(raw)
    return create_estimator(name, **overrides)


def config_hash(name: str) -> str:
    """Short hash of an estimator's effective configuration (cache invalidation key)."""
    config = build_estimator(name).config.model_dump_json()
    return hashlib.sha256(f"{name}:{config}".encode()).hexdigest()[:12]


def sample_pairs(dataset: Dataset, count: int) -> list[int]:
    """``count`` pair indices evenly spaced through the file (all when count >= size)."""
    if count >= len(dataset):
        return list(range(len(dataset)))
    return sorted({round(i) for i in np.linspace(0, len(dataset) - 1, count)})


def current_rss_mb() -> float:
    with open("/proc/self/statm") as handle:
        pages = int(handle.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


# ---- worker: one estimator, one data set, in its own process --------------------------------


def run_worker(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    dataset = load_dataset(args.data[0])
    estimator = build_estimator(args.estimator)
    digest = config_hash(args.estimator)
    todo = [int(i) for i in args.indices.split(",") if i]
    baseline = current_rss_mb()
    start = time.perf_counter()
    try:
        estimator.setup()  # model loading is reported as setup_s, not as per-pair time
    except Exception as e:  # unavailable weights: every pair then records the failure status
        print(f"{args.estimator}: setup failed: {e}", file=sys.stderr)
    setup_s = time.perf_counter() - start
    with open(args.cache, "a", encoding="utf-8") as out:
        for position, index in enumerate(todo):
            pair = dataset.pairs[index]
            result = estimator.estimate_pair(pair, seed=0)
            candidate = result.candidate
            e_R, e_t = (
                pose_errors(candidate.cam1_from_cam0, pair.cam1_from_cam0)
                if pair.cam1_from_cam0 is not None
                else (float("nan"),) * 2
            )
            record = {
                "kind": "pair",
                "set": dataset.name,
                "estimator": args.estimator,
                "config": digest,
                "pair_id": pair.pair_id,
                "status": candidate.status,
                "e_R": e_R,
                "e_t": e_t,
                "error": max(e_R, e_t),
                "total_s": candidate.total_s,
                "first": position == 0,
                "runtime_s": candidate.runtime_s,
                "num_matches": candidate.num_matches,
                "num_inliers": candidate.num_inliers,
                "message": candidate.message,
            }
            out.write(json.dumps(record) + "\n")
            out.flush()
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        out.write(
            json.dumps(
                {
                    "kind": "memory",
                    "set": dataset.name,
                    "estimator": args.estimator,
                    "config": digest,
                    "peak_rss_mb": peak - baseline,
                    "pairs": len(todo),
                    "setup_s": setup_s,
                    "wall_s": time.perf_counter() - start,
                }
            )
            + "\n"
        )
    return 0


# ---- orchestration --------------------------------------------------------------------------


def read_cache(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    records = []
    with path.open(encoding="utf-8") as handle:
        for line in handle:
            if line.strip():
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError:
                    continue  # a line cut by an interrupted run
    return records


def run_missing(args: argparse.Namespace, names: Sequence[str]) -> None:
    cache = Path(args.cache)
    cache.parent.mkdir(parents=True, exist_ok=True)
    digests = {name: config_hash(name) for name in names}
    for folder in args.data:
        dataset = load_dataset(folder)
        indices = sample_pairs(dataset, args.pairs)
        for name in names:
            done = {
                r["pair_id"]
                for r in read_cache(cache)
                if r.get("kind") == "pair"
                and r["set"] == dataset.name
                and r["estimator"] == name
                and r["config"] == digests[name]
            }
            todo = [i for i in indices if dataset.pairs[i].pair_id not in done]
            if not todo:
                continue
            print(f"[{dataset.name}] {name}: {len(todo)} pairs", file=sys.stderr, flush=True)
            command = [
                sys.executable,
                __file__,
                "--worker",
                "--data",
                str(folder),
                "--estimator",
                name,
                "--indices",
                ",".join(map(str, todo)),
                "--threads",
                str(args.threads),
                "--cache",
                str(cache),
            ]
            subprocess.run(command, check=True)


def summarise(
    records: list[dict[str, Any]], names: Sequence[str], set_name: str, pair_ids: set[str]
) -> dict[str, Any]:
    """Per-estimator metrics, oracle, wins on the pairs every estimator has a result for."""
    latest: dict[tuple[str, str], dict[str, Any]] = {}
    memory: dict[str, float] = {}
    for r in records:
        if r["set"] != set_name or r["estimator"] not in names:
            continue
        if r.get("kind") == "memory":
            memory[r["estimator"]] = max(memory.get(r["estimator"], 0.0), r["peak_rss_mb"])
        elif r["pair_id"] in pair_ids:
            latest[(r["estimator"], r["pair_id"])] = r
    pairs = sorted(p for p in pair_ids if all((n, p) in latest for n in names))
    errors = np.array([[latest[(n, p)]["error"] for p in pairs] for n in names], dtype=float)
    errors = np.nan_to_num(errors, nan=FAILURE_ERROR_DEG)
    oracle = errors.min(axis=0)
    oracle_auc5 = pose_auc(oracle, [5.0])[0]
    wins = np.zeros(len(names))
    for column in range(len(pairs)):
        if oracle[column] >= FAILURE_ERROR_DEG:
            continue
        tied = np.flatnonzero(errors[:, column] <= oracle[column] + 1e-9)
        wins[tied] += 1.0 / len(tied)
    solved = errors < SOLVED_THRESHOLD_DEG
    rows: list[dict[str, Any]] = []
    for i, name in enumerate(names):
        runs = [latest[(name, p)] for p in pairs]
        times = [r["total_s"] for r in runs if not r.get("first")] or [r["total_s"] for r in runs]
        without = np.delete(errors, i, axis=0).min(axis=0) if len(names) > 1 else oracle
        rows.append(
            {
                "estimator": name,
                **dict(
                    zip(
                        ("auc@5", "auc@10", "auc@20"),
                        pose_auc(errors[i], [5.0, 10.0, 20.0]),
                        strict=True,
                    )
                ),
                "failure_rate": float(np.mean([r["status"] != "ok" for r in runs])),
                "median_s": float(np.median(times)),
                "peak_rss_mb": memory.get(name, float("nan")),
                "win_fraction": float(wins[i] / len(pairs)),
                "sole_solved@10": int(np.sum(solved[i] & (solved.sum(axis=0) == 1))),
                "oracle_drop@5": float(oracle_auc5 - pose_auc(without, [5.0])[0]),
            }
        )
    oracle_aucs = pose_auc(oracle, [5.0, 10.0, 20.0])
    best = max(rows, key=lambda row: row["auc@5"])
    return {
        "set": set_name,
        "pairs": len(pairs),
        "rows": rows,
        "oracle": dict(zip(("auc@5", "auc@10", "auc@20"), oracle_aucs, strict=True)),
        "best_single": best["estimator"],
        "oracle_gain@5": float(oracle_aucs[0] - best["auc@5"]),
    }


def markdown(summary: dict[str, Any]) -> str:
    lines = [
        f"### {summary['set']} ({summary['pairs']} pairs)",
        "",
        "| estimator | AUC@5 | AUC@10 | AUC@20 | fail | s/pair | peak MB | wins | "
        "sole@10° | oracle drop@5 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        lines.append(
            f"| {row['estimator']} | {row['auc@5']:.3f} | {row['auc@10']:.3f} | "
            f"{row['auc@20']:.3f} | {row['failure_rate']:.0%} | {row['median_s']:.2f} | "
            f"{row['peak_rss_mb']:.0f} | {row['win_fraction']:.0%} | {row['sole_solved@10']} | "
            f"{row['oracle_drop@5']:.3f} |"
        )
    oracle = summary["oracle"]
    lines.append(
        f"| **oracle** | {oracle['auc@5']:.3f} | {oracle['auc@10']:.3f} | "
        f"{oracle['auc@20']:.3f} | | | | | | |"
    )
    lines += [
        "",
        f"Oracle gain over the best single estimator ({summary['best_single']}): "
        f"{summary['oracle_gain@5'] * 100:+.1f} AUC@5 points.",
        "",
    ]
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--data",
        action="append",
        required=True,
        help="data set folder (images/ + pairs.jsonl); repeatable",
    )
    parser.add_argument("--pairs", type=int, default=20, help="pairs per set (evenly spaced)")
    parser.add_argument(
        "--estimators",
        default=",".join(DEFAULT_ESTIMATORS),
        help="comma-separated registry names (default: the default set)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads per worker")
    parser.add_argument(
        "--cache",
        default="runs/bench_estimators.jsonl",
        help="JSONL of per-pair results; reused across runs",
    )
    parser.add_argument("--markdown", help="write the tables here as well as to stdout")
    parser.add_argument("--json", help="write the summaries as JSON here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--estimator", help=argparse.SUPPRESS)
    parser.add_argument("--indices", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.worker:
        return run_worker(args)
    names = [n for n in args.estimators.split(",") if n]
    run_missing(args, names)
    records = read_cache(Path(args.cache))
    digests = {name: config_hash(name) for name in names}
    records = [r for r in records if r.get("config") == digests.get(r.get("estimator", ""))]
    summaries, sections = [], []
    for folder in args.data:
        dataset = load_dataset(folder)
        ids = {dataset.pairs[i].pair_id for i in sample_pairs(dataset, args.pairs)}
        summary = summarise(records, names, dataset.name, ids)
        summaries.append(summary)
        sections.append(markdown(summary))
    text = "\n".join(sections)
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text, encoding="utf-8")
    if args.json:
        Path(args.json).write_text(json.dumps(summaries, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
