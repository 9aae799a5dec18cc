"""Regenerate the example traces in ``traces/examples/`` from the bundled sample.

Run from anywhere: ``.venv/bin/python -m poseagent.traces.examples`` (about 20 s on a CPU).
Three real runs of the agent (fixed order sift → orb_teblid → xfeat, the geometric verifier,
the profiling tool) with image paths relative to the repository root so the files do not depend
on where the checkout lives:

- ``accept.jsonl``: the default policy accepts the rank-1 candidate;
- ``fallback.jsonl``: tight thresholds (tau_R=0.05°, tau_t=0.5°, K=3) reject every candidate,
  so the policy continues down the route and falls back;
- ``failed.jsonl``: image 1 is missing, every estimator fails, the answer is a failure.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SAMPLE = Path("poseagent/sample/tum_fr3_office_small")
ESTIMATORS = ("sift", "orb_teblid", "xfeat")


def regenerate(out: Path = REPO / "traces" / "examples") -> list[Path]:
    """Write the three example traces; returns their paths."""
    from agents.pose_agent import PoseAgent
    from policies.fallback import FallbackConfig
    from tools.core.dataset import load_dataset

    os.chdir(REPO)  # tools read the repository-relative image paths from here
    pairs = load_dataset(SAMPLE).pairs

    def relative(index: int) -> object:
        pair = pairs[index]
        return pair.model_copy(
            update={
                "image0": SAMPLE / "images" / pair.image0.name,
                "image1": SAMPLE / "images" / pair.image1.name,
            }
        )

    out.mkdir(parents=True, exist_ok=True)
    runs = [
        ("accept.jsonl", FallbackConfig(), relative(0)),
        ("fallback.jsonl", FallbackConfig(tau_R=0.05, tau_t=0.5, K=3), relative(1)),
    ]
    broken = relative(2)
    broken = broken.model_copy(update={"image1": SAMPLE / "images" / "missing.png"})  # type: ignore[attr-defined]
    runs.append(("failed.jsonl", FallbackConfig(), broken))
    written = []
    for name, policy, pair in runs:
        agent = PoseAgent.from_pretrained(
            planner="fixed",
            verifier="geometric",
            estimators=list(ESTIMATORS),
            policy=policy,
            planner_options={"order": list(ESTIMATORS)},
        )
        path = out / name
        agent.run(pair, trace_path=path)  # type: ignore[arg-type]
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m poseagent.traces.examples", description=__doc__
    )
    parser.add_argument("--out", type=Path, default=REPO / "traces" / "examples")
    args = parser.parse_args(argv)
    for path in regenerate(args.out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
