"""Replay throughput: 1,000 traces (the committed examples replicated) must replay in < 2 s.

``.venv/bin/python benchmarks/bench_replay.py [--n 1000]``. Three paths, each timed end to end:

- ``fast``: read each trace file, summarise it and re-run the route + fallback policy over the
  recorded outputs (:func:`poseagent.traces.simulate_trace`): the path for bulk replays and
  policy sweeps, the one the < 2 s target is for;
- ``fast (parsed)``: the same on already parsed traces (policy alone);
- ``loop``: the full agentkit loop with the real planner (:func:`replay_trace`), on the first
  ``--loop-sample`` traces (all of them with ``--loop-sample N``), extrapolated to ``n``: the
  exact, auditable path.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from poseagent.traces import load_summary, replay_trace, simulate_trace

EXAMPLES = Path(__file__).resolve().parents[1] / "traces" / "examples"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--loop-sample", type=int, default=30)
    args = parser.parse_args()
    sources = sorted(EXAMPLES.glob("*.jsonl"))
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i in range(args.n):
            target = Path(tmp) / f"trace{i:05d}.jsonl"
            shutil.copyfile(sources[i % len(sources)], target)
            paths.append(target)
        start = time.perf_counter()
        summaries = [load_summary(p) for p in paths]
        decisions = [simulate_trace(s).decisions for s in summaries]
        fast = time.perf_counter() - start
        start = time.perf_counter()
        for s in summaries:
            simulate_trace(s)
        parsed = time.perf_counter() - start
        agree = sum(
            d == [p.name for p in s.policy] for d, s in zip(decisions, summaries, strict=True)
        )
        start = time.perf_counter()
        sample = paths[: args.loop_sample]
        identical = sum(replay_trace(p).identical for p in sample)
        loop = (time.perf_counter() - start) / len(sample) * args.n
    print(f"traces: {args.n} (replicas of {len(sources)} examples)")
    print(f"fast replay (read + policy): {fast:.3f} s  ({agree}/{args.n} reproduce the recording)")
    print(f"fast replay (parsed):        {parsed:.3f} s")
    how = "all" if len(sample) == args.n else f"extrapolated from {len(sample)}"
    print(f"loop replay ({how}): {loop:.3f} s  ({identical}/{len(sample)} identical)")
    print("target: < 2 s for the fast path:", "PASS" if fast < 2.0 else "FAIL")
    print("           for the loop path:", "PASS" if loop < 2.0 else "FAIL")
    return 0 if fast < 2.0 and agree == args.n else 1


if __name__ == "__main__":
    raise SystemExit(main())
