"""Benchmark the verifiers: seconds per candidate once the pair's features exist.

For each data set, N pairs evenly spaced through ``pairs.jsonl`` get one run context each; the
first call on a pair pays the pair-level work (the profile's ORB/XFeat matches for
``verify_geometric``, the backbone tokens for ``verify_pvn``), reported separately as
``pair_s``; then C candidates (the ground truth turned by random angles) are verified in the same
context, and their wall times are the per-candidate cost, reported as median and 90th
percentile. Models load and one warm-up pair runs before timing.

Example (what BENCHMARKS.md reports)::

    .venv/bin/python benchmarks/bench_verifier.py --data poseagent/sample/tum_fr3_office_small \\
        --pairs 10 --candidates 10 --threads 1 --markdown runs/bench_verifier.md
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from agentkit.tool import ToolContext  # noqa: E402
from poseagent.tables.builder import configure_threads  # noqa: E402
from poseagent.verification.augment import perturb_direction, perturb_rotation  # noqa: E402
from tools.core.candidate import PoseCandidate  # noqa: E402
from tools.core.dataset import Dataset, load_dataset  # noqa: E402
from tools.core.pair import ImagePair  # noqa: E402
from tools.core.pose import RelativePose  # noqa: E402
from tools.verifiers.base import VerifierTool  # noqa: E402
from tools.verifiers.registry import create_verifier  # noqa: E402


def evenly_spaced(dataset: Dataset, count: int) -> list[ImagePair]:
    """``count + 1`` ground-truth pairs spread over the file (the first is the warm-up)."""
    pairs = [p for p in dataset.pairs if p.cam1_from_cam0 is not None]
    indices = np.unique(
        np.linspace(0, len(pairs) - 1, min(len(pairs), count + 1)).round().astype(int)
    )
    return [pairs[i] for i in indices]


def candidate_inputs(pair: ImagePair, count: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """``count`` verify-tool inputs: the truth turned by log-uniform angles (0.1°–30°)."""
    assert pair.cam1_from_cam0 is not None
    R, t = pair.cam1_from_cam0.rotation, pair.cam1_from_cam0.translation
    inputs = []
    for _ in range(count):
        angle = float(np.exp(rng.uniform(np.log(0.1), np.log(30.0))))
        pose = RelativePose.from_Rt(
            perturb_rotation(R, angle, rng), perturb_direction(t, angle, rng)
        )
        candidate = PoseCandidate(
            estimator="xfeat",
            status="ok",
            num_matches=500,
            num_inliers=300,
            inlier_ratio=0.6,
            cam1_from_cam0=pose,
        )
        inputs.append(
            {
                "image0": str(pair.image0),
                "image1": str(pair.image1),
                "K0": pair.K0,
                "K1": pair.K1,
                "candidate": candidate.model_dump(mode="json"),
            }
        )
    return inputs


def bench_verifier(
    tool: VerifierTool, pairs: list[ImagePair], candidates: int, seed: int
) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    per_candidate, per_pair = [], []
    for index, pair in enumerate(pairs):
        ctx = ToolContext()
        for position, raw in enumerate(candidate_inputs(pair, candidates + 1, rng)):
            args = tool.parse_input(raw)
            start = time.perf_counter()
            output = tool.run(args, ctx)
            seconds = time.perf_counter() - start
            if index == 0:
                continue  # warm-up pair
            if position == 0:
                per_pair.append(output.pair_time_s)
            else:
                per_candidate.append(seconds)
    return {
        "candidates": len(per_candidate),
        "pairs": len(per_pair),
        "candidate_median_ms": float(np.median(per_candidate) * 1000),
        "candidate_p90_ms": float(np.percentile(per_candidate, 90) * 1000),
        "pair_median_s": float(np.median(per_pair)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--data", type=Path, action="append", required=True, help="a data-set folder (repeatable)"
    )
    parser.add_argument("--pairs", type=int, default=10, help="timed pairs per set")
    parser.add_argument("--candidates", type=int, default=10, help="candidates per pair")
    parser.add_argument("--verifiers", default="geometric,pvn")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--markdown", type=Path, help="also write the table here")
    args = parser.parse_args()
    configure_threads(args.threads)
    results: dict[str, dict[str, Any]] = {}
    for name in args.verifiers.split(","):
        tool = create_verifier(name.strip())
        setup = getattr(tool, "setup", None)
        if setup is not None:
            setup()
        for folder in args.data:
            dataset = load_dataset(folder)
            results[f"{name}/{dataset.name}"] = bench_verifier(
                tool, evenly_spaced(dataset, args.pairs), args.candidates, args.seed
            )
    lines = [
        "| verifier / set | pairs | candidates | per candidate median (ms) | p90 (ms) | "
        "pair-level work median (s) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for key, r in results.items():
        lines.append(
            f"| {key} | {r['pairs']} | {r['candidates']} | "
            f"{r['candidate_median_ms']:.1f} | {r['candidate_p90_ms']:.1f} | "
            f"{r['pair_median_s']:.2f} |"
        )
    table = "\n".join(lines)
    print(json.dumps(results, indent=1))
    print(table)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
