"""Benchmark the profiling agent: seconds per pair for each profiling tool and in total.

For each data set, N pairs evenly spaced through ``pairs.jsonl`` (so every scene is sampled) are
profiled at 640 px by one :class:`~agents.profiling_agent.ProfilingAgent`. Models load before
the first pair and one warm-up pair (the first) is excluded, so the numbers are steady-state
per-pair costs. ``load`` is decoding and resizing both images; ``total`` includes it.

The report, per set: median and 90th percentile seconds per tool and in total, and how many
pairs each tool could not fully profile (status other than ``ok``, e.g. too few matches).

Example (what BENCHMARKS.md reports)::

    .venv/bin/python benchmarks/bench_profile.py \\
        --data ../shared/data/tum_fr3_office_small --data ../shared/data/sfm_landmarks \\
        --pairs 20 --threads 1 --markdown runs/bench_profile.md
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from agents.profiling_agent import PairProfile, ProfilingAgent  # noqa: E402
from poseagent.tables.builder import configure_threads  # noqa: E402
from tools.core.dataset import Dataset, load_dataset  # noqa: E402
from tools.core.pair import ImagePair  # noqa: E402
from tools.profilers.schema import ABLATIONS  # noqa: E402


def evenly_spaced(dataset: Dataset, count: int) -> list[ImagePair]:
    """``count + 1`` pairs spread over the file (the first is the warm-up pair)."""
    pairs = list(dataset.pairs)
    wanted = min(len(pairs), count + 1)
    indices = np.unique(np.linspace(0, len(pairs) - 1, wanted).round().astype(int))
    return [pairs[i] for i in indices]


def bench_set(agent: ProfilingAgent, dataset: Dataset, count: int) -> dict[str, Any]:
    """Profile ``count`` pairs after one warm-up pair; per-step timing samples and statuses."""
    pairs = evenly_spaced(dataset, count)
    agent.profile_pair(pairs[0])  # warm-up: first inference of each network, lazy imports
    profiles: list[PairProfile] = [agent.profile_pair(pair) for pair in pairs[1:]]
    timings: dict[str, list[float]] = defaultdict(list)
    not_ok: Counter[str] = Counter()  # "tool status" → pairs
    for profile in profiles:
        for step, seconds in profile.timings_s.items():
            timings[step].append(seconds)
        not_ok.update(
            f"{name} {status}" for name, status in profile.status.items() if status != "ok"
        )
    return {
        "dataset": dataset.name,
        "pairs": len(profiles),
        "image_size": image_size(pairs[-1].image0),
        "timings": dict(timings),
        "not_ok": dict(not_ok),
    }


def image_size(path: Path) -> str:
    """``WxH`` of an image file (sets differ in resolution, which the load step pays for)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    return "unreadable" if image is None else f"{image.shape[1]}x{image.shape[0]}"


def markdown(results: list[dict[str, Any]], threads: int, groups: str) -> str:
    """Median (p90) milliseconds per tool and set, as a Markdown table."""
    steps = list(results[0]["timings"])
    header = "| step | " + " | ".join(
        f"{r['dataset']} ({r['pairs']} pairs, {r['image_size']})" for r in results
    )
    lines = [
        f"Profiling time per pair, median (p90) ms, {threads} thread(s), groups={groups}:",
        "",
        header + " |",
        "|---|" + "---:|" * len(results),
    ]
    for step in steps:
        cells = []
        for result in results:
            samples = np.asarray(result["timings"].get(step, [np.nan])) * 1000
            cells.append(f"{np.median(samples):.1f} ({np.percentile(samples, 90):.1f})")
        name = f"**{step}**" if step == "total" else f"`{step}`"
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    notes = [
        f"{r['dataset']}: "
        + ", ".join(f"{tool} {count}/{r['pairs']}" for tool, count in sorted(r["not_ok"].items()))
        for r in results
        if r["not_ok"]
    ]
    if notes:
        lines += ["", "Pairs whose tool status was not ok: " + "; ".join(notes)]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--data",
        type=Path,
        action="append",
        required=True,
        help="a pairs.jsonl data-set folder (repeatable)",
    )
    parser.add_argument("--pairs", type=int, default=20, help="timed pairs per set")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch/OpenCV intra-op threads (1: what a table-build worker uses on a busy machine)",
    )
    parser.add_argument(
        "--groups",
        default="all",
        choices=sorted(ABLATIONS),
        help="feature groups to profile (fewer groups run fewer tools)",
    )
    parser.add_argument("--markdown", type=Path, help="also write the table here")
    parser.add_argument("--json", type=Path, help="write every timing sample here")
    args = parser.parse_args(argv)

    configure_threads(args.threads)
    agent = ProfilingAgent(groups=args.groups)
    agent.setup()
    results = [bench_set(agent, load_dataset(folder), args.pairs) for folder in args.data]
    report = markdown(results, args.threads, args.groups)
    print(report)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(report, encoding="utf-8")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
