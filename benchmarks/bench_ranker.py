"""Benchmark the learned ranker: milliseconds per pair to route the full estimator set.

Each timed call is one :meth:`LearnedRanker.plan` on one pair's profile (schema check, feature
vector, one batched ``inplace_predict`` over the N candidate rows, sorting, the ``Route``
model), i.e. exactly what the agent loop pays per pair. Profiles come from the profile tables
(``--tables``, one per pair, cycled) when present, else from the bundled sample pair's profile.
The first ``--warmup`` calls are excluded. DESIGN target: under 5 ms (the paper reports 25 ms).

Example (what BENCHMARKS.md reports)::

    .venv/bin/python benchmarks/bench_ranker.py --tables data/tables --calls 2000
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from policies.learned_ranker import LearnedRanker  # noqa: E402
from policies.route import RouteContext  # noqa: E402

SAMPLE_PROFILE = ROOT / "tests" / "ranking" / "data" / "sample_profile.json"


def load_profiles(
    tables: Path | None, names: list[str], limit: int
) -> list[dict[str, float | None]]:
    """Up to ``limit`` feature dicts from ``tables/*/profiles.parquet``, else the sample's."""
    profiles: list[dict[str, float | None]] = []
    if tables is not None and tables.is_dir():
        import pyarrow.parquet as pq

        for path in sorted(tables.glob("*/profiles.parquet")):
            table = pq.read_table(path)
            columns = [n for n in names if n in table.column_names]
            for row in table.select(columns).slice(0, limit).to_pylist():
                profiles.append(dict(row))
    if not profiles:
        payload = json.loads(SAMPLE_PROFILE.read_text(encoding="utf-8"))
        profiles.append(dict(payload["features"]))
    return profiles


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", type=Path, help="ranker folder (default: the shipped one)")
    parser.add_argument("--tables", type=Path, default=ROOT / "data" / "tables")
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--profiles", type=int, default=50, help="profiles per set to cycle")
    args = parser.parse_args()

    ranker = LearnedRanker.from_pretrained(args.model)
    candidates = ranker.estimators
    profiles = load_profiles(args.tables, ranker.metadata.feature_names, args.profiles)
    contexts = [
        RouteContext(pair_id=f"p{i}", features=f, candidates=candidates)
        for i, f in enumerate(profiles)
    ]
    times_ms = []
    for call in range(args.warmup + args.calls):
        context = contexts[call % len(contexts)]
        start = time.perf_counter()
        ranker.plan(context)
        elapsed = (time.perf_counter() - start) * 1e3
        if call >= args.warmup:
            times_ms.append(elapsed)
    # The bare model cost, for comparison: one predict over the N rows of one pair.
    vector = np.array(
        [
            [
                np.nan if v is None else v
                for v in (profiles[0].get(n) for n in ranker.metadata.feature_names)
            ]
        ],
        dtype=np.float64,
    )
    predict_ms = []
    for _ in range(args.calls):
        start = time.perf_counter()
        ranker.score_profiles(vector)
        predict_ms.append((time.perf_counter() - start) * 1e3)
    t = np.asarray(times_ms)
    print(
        f"learned ranker: {len(candidates)} estimators, {len(contexts)} distinct profiles, "
        f"{args.calls} calls, model {ranker.source}"
    )
    print(
        f"plan(): median {np.median(t):.3f} ms, p90 {np.percentile(t, 90):.3f} ms, "
        f"max {t.max():.3f} ms per pair"
    )
    print(f"predict only: median {np.median(predict_ms):.3f} ms per pair")
    return 0


if __name__ == "__main__":
    sys.exit(main())
