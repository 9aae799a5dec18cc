"""How far can verification from correspondences go? An upper-bound study over the tables.

The geometric verifier checks each candidate against the profile's own matches (ORB and XFeat at
640 px). The obvious stronger evidence is the correspondences of the estimators themselves: every
candidate checked against the inliers of all the *other* estimators, thousands of matches from
eight independent RANSACs. The tables do not store correspondences, so this reruns the table's
estimators (same configurations, same seeds; the poses are checked against the table's) on a
seeded sample of pairs and caches their inlier matches under ``--cache`` (resumable: cached pairs
are skipped). It then scores each candidate, pair by pair, and picks the lowest cost:

- ``consensus``: the mean over the other estimators of their inliers' Sampson error under the
  candidate, truncated at 2 mrad (each estimator weighted equally) — a verifier that could ship;
- ``gt-filtered (cheat)``: the same cost on only those pooled inliers that the ground truth itself
  explains within 1 mrad, truncated and as a least-squares cost — verification with a perfect
  outlier filter, which no verifier has; it bounds what epipolar consistency can tell apart;

and sets them beside the best standalone estimator, the learned verifier's out-of-fold selection
(``--predictions``, from ``poseagent verify eval``) and the oracle. Two more rows combine instead
of choosing: the best standalone's and the learned verifier's pick, refined (poselib, Cauchy
loss) on every estimator's inliers within 2 mrad of that pose; with ``--agent``, PoseAgent's
returned pose (default policy, replayed over the tables as ``poseagent eval`` does) as is and
refined on the inliers of only the estimators it ran, which is what the agent could do at run
time (when it ran two or more). It also reports how often the
ground-truth pose explains the other estimators' inliers *worse* (higher median Sampson error)
than the best standalone estimator's pose, by that estimate's true error: where image evidence
prefers the estimate over the ground truth, no image-based verifier can recover the oracle's
choice.

Examples (what BENCHMARKS.md reports; 5–20 s of estimator time per pair on one core)::

    .venv/bin/python benchmarks/bench_verification_ceiling.py \\
        --set sfm_landmarks --set sfm_museum_objects --pairs-per-set 150 \\
        --predictions runs/evaluation/verify_eval/predictions.csv --agent --workers 2 \\
        --markdown runs/verification_ceiling_sfm.md
    .venv/bin/python benchmarks/bench_verification_ceiling.py \\
        --set kitti_odom_a --set scannet_superglue_sample --set strecha_mvs \\
        --set tum_fr1_rpy --set tum_fr3_office_small --pairs-per-set 60 \\
        --predictions runs/evaluation/verify_eval/predictions.csv --agent --workers 2 \\
        --markdown runs/verification_ceiling_other.md
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from policies.fallback import FallbackConfig  # noqa: E402
from poseagent.evaluation.policy_eval import run_policy  # noqa: E402
from poseagent.evaluation.report import build_inputs  # noqa: E402
from poseagent.tables.builder import configure_threads, read_table  # noqa: E402
from poseagent.tables.candidates import row_error, row_pose  # noqa: E402
from poseagent.tables.report import CANDIDATES_FILE, complete_pairs, set_figures  # noqa: E402
from poseagent.traces.tables import load_predictions  # noqa: E402
from poseagent.verification.pair_cache import safe_name  # noqa: E402
from poseagent.verification.replay import REPLAY_DIR  # noqa: E402
from tools.core.argtypes import positive_int  # noqa: E402
from tools.core.dataset import load_dataset  # noqa: E402
from tools.core.metrics import pose_auc, pose_errors  # noqa: E402
from tools.core.pair import ImagePair  # noqa: E402
from tools.core.pose import RelativePose  # noqa: E402
from tools.estimators.registry import create_estimator  # noqa: E402
from tools.verifiers.epipolar import normalised_points, refine_pose, sampson_angles  # noqa: E402

TRUNCATE_MRAD = 2.0  # consensus cost: an inlier further than this counts as an outlier
GT_INLIER_MRAD = 1.0  # the cheat's filter: pooled inliers the ground truth explains this well
ERROR_BUCKETS_DEG = ((0.0, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, 180.0))
BEST = "best standalone"
BEST_REFINED = "best standalone, refined on all inliers"
LEARNED = "learned verifier (out of fold)"
LEARNED_REFINED = "learned verifier, refined on all inliers"
CONSENSUS = "consensus on other estimators' inliers"
CHEAT_TRUNCATED = "gt-filtered, truncated (cheat)"
CHEAT_SQUARED = "gt-filtered, least squares (cheat)"
AGENT = "PoseAgent (default policy)"
AGENT_REFINED = "PoseAgent, refined on the inliers of the estimators it ran (2 or more)"
ORACLE = "oracle"
STRATEGIES = (
    BEST,
    BEST_REFINED,
    LEARNED,
    LEARNED_REFINED,
    AGENT,
    AGENT_REFINED,
    CONSENSUS,
    CHEAT_TRUNCATED,
    CHEAT_SQUARED,
    ORACLE,
)
SELECTION_COSTS = (CONSENSUS, CHEAT_TRUNCATED, CHEAT_SQUARED)

_estimators: dict[str, Any] = {}


def sample_pairs(data_root: Path, dataset: str, count: int, seed: int) -> list[ImagePair]:
    """``count`` seeded-random ground-truth pairs of the set, in sampling order."""
    pairs = [p for p in load_dataset(data_root / dataset) if p.cam1_from_cam0 is not None]
    indices = random.Random(seed).sample(range(len(pairs)), min(count, len(pairs)))
    return [pairs[i] for i in indices]


def cache_path(cache: Path, dataset: str, pair: ImagePair) -> Path:
    return cache / dataset / f"{safe_name(pair.pair_id)}.npz"


def _init_worker(names: Sequence[str]) -> None:
    configure_threads(1)
    for name in names:
        estimator = create_estimator(name)
        estimator.setup()
        _estimators[name] = estimator


def _run_pair(job: tuple[str, ImagePair, Path]) -> tuple[str, str, float]:
    """Every estimator on one pair; their poses and inlier correspondences to ``path``."""
    dataset, pair, path = job
    start = time.perf_counter()
    arrays: dict[str, np.ndarray] = {}
    for name, estimator in _estimators.items():
        try:
            result = estimator.estimate_pair(pair)
        except Exception as e:  # one estimator's bug must not lose the pair's others
            print(f"{dataset}/{pair.pair_id} {name}: {type(e).__name__}: {e}", file=sys.stderr)
            continue
        if result.correspondences is not None:
            points0, points1, _, inliers = result.correspondences.arrays()
            arrays[f"{name}:p0"] = points0[inliers].astype(np.float32)
            arrays[f"{name}:p1"] = points1[inliers].astype(np.float32)
        pose = result.candidate.cam1_from_cam0
        if result.candidate.ok and pose is not None:
            arrays[f"{name}:R"] = np.asarray(pose.R, dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)
    return dataset, pair.pair_id, time.perf_counter() - start


def collect(jobs: list[tuple[str, ImagePair, Path]], names: Sequence[str], workers: int) -> None:
    todo = [job for job in jobs if not job[2].exists()]
    print(f"{len(jobs) - len(todo)} pairs cached, {len(todo)} to run", flush=True)
    if not todo:
        return
    with Pool(workers, initializer=_init_worker, initargs=(list(names),)) as pool:
        for done, (dataset, pair_id, seconds) in enumerate(pool.imap_unordered(_run_pair, todo), 1):
            print(f"[{done}/{len(todo)}] {dataset}/{pair_id} {seconds:.1f}s", flush=True)


@dataclass
class PairResult:
    dataset: str
    picked_errors: dict[str, float]  # strategy -> true max(e_R, e_t) of its pick
    gt_worse: bool | None  # GT explains the others' inliers worse than the best standalone
    best_standalone_error: float
    pose_mismatch: int  # estimators whose rerun pose differs from the table's


def _inlier_sets(
    stored: Any, names: Sequence[str], K0: np.ndarray, K1: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for name in names:
        if f"{name}:p0" in stored and len(stored[f"{name}:p0"]) > 0:
            out[name] = (
                normalised_points(stored[f"{name}:p0"].astype(np.float64), K0),
                normalised_points(stored[f"{name}:p1"].astype(np.float64), K1),
            )
    return out


def _sampson_mrad(R: np.ndarray, t: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    errors = sampson_angles(R, t, x0, x1) * 1000.0
    return np.where(np.isfinite(errors), errors, 1e6)


def analyse_pair(
    dataset: str,
    pair: ImagePair,
    stored: Any,
    rows: dict[str, dict[str, Any]],
    best_standalone: str,
    predicted: dict[str, float] | None,
    agent: tuple[list[str], str] | None = None,
) -> PairResult | None:
    """``predicted``: the learned verifier's max(ê_R, ê_t) per estimator; ``agent``: the
    estimators PoseAgent ran on the pair, in order, and the one it returned."""
    truth = pair.cam1_from_cam0
    assert truth is not None
    errors = {name: row_error(row) for name, row in rows.items()}
    poses = {
        name: (pose.rotation, pose.translation)
        for name, row in rows.items()
        if row["status"] == "ok" and (pose := row_pose(row)) is not None
    }
    if not poses:
        return None
    mismatch = sum(
        1
        for name, (R, _) in poses.items()
        if f"{name}:R" not in stored or np.abs(stored[f"{name}:R"] - R).max() > 1e-6
    )
    K0 = np.asarray(pair.K0, dtype=np.float64)
    K1 = np.asarray(pair.K1, dtype=np.float64)
    inliers = _inlier_sets(stored, list(rows), K0, K1)
    R_gt, t_gt = truth.rotation, truth.translation
    gt_error = {name: _sampson_mrad(R_gt, t_gt, x0, x1) for name, (x0, x1) in inliers.items()}

    costs: dict[str, dict[str, float]] = {s: {} for s in SELECTION_COSTS}
    for name, (R, t) in poses.items():
        by_source = {o: _sampson_mrad(R, t, x0, x1) for o, (x0, x1) in inliers.items()}
        per_other = [
            float(np.mean(np.minimum(e, TRUNCATE_MRAD))) for o, e in by_source.items() if o != name
        ]
        costs[CONSENSUS][name] = float(np.mean(per_other)) if per_other else np.inf
        # The cheats use every estimator's GT-consistent inliers, its own included.
        good = [e[gt_error[o] < GT_INLIER_MRAD] for o, e in by_source.items()]
        pooled = np.concatenate(good) if good else np.zeros(0)
        costs[CHEAT_TRUNCATED][name] = (
            float(np.mean(np.minimum(pooled, TRUNCATE_MRAD))) if pooled.size else np.inf
        )
        costs[CHEAT_SQUARED][name] = float(np.mean(pooled**2)) if pooled.size else np.inf

    def pick(cost: dict[str, float]) -> str:
        return min(cost, key=lambda name: (cost[name], name))

    def refined_error(name: str, among: Sequence[str] | None = None) -> float:
        """The error of ``name``'s pose refined on the inliers of the estimators ``among``
        (default: all, its own included) that it explains within the truncation: combining
        the candidates' evidence, not choosing between them."""
        sources = [other for other in (among or inliers) if other in inliers]
        if name not in poses or not sources:
            return errors[name]
        R, t = poses[name]
        x0 = np.vstack([inliers[other][0] for other in sources])
        x1 = np.vstack([inliers[other][1] for other in sources])
        near = _sampson_mrad(R, t, x0, x1) < TRUNCATE_MRAD
        refined = refine_pose(R, t, x0[near], x1[near])
        if refined is None:
            return errors[name]
        return max(pose_errors(RelativePose.from_Rt(*refined), truth))

    picked = {
        BEST: errors[best_standalone],
        BEST_REFINED: refined_error(best_standalone),
        ORACLE: min(errors.values()),
        **{strategy: errors[pick(cost)] for strategy, cost in costs.items()},
    }
    if predicted is not None:
        choice = pick({name: predicted.get(name, np.inf) for name in poses})
        picked[LEARNED] = errors[choice]
        picked[LEARNED_REFINED] = refined_error(choice)
    if agent is not None:
        ran, returned = agent
        picked[AGENT] = errors[returned]
        picked[AGENT_REFINED] = refined_error(returned, ran) if len(ran) >= 2 else errors[returned]

    gt_worse = None
    if best_standalone in poses:
        R, t = poses[best_standalone]
        others = [o for o in inliers if o != best_standalone]
        if others:
            x0 = np.vstack([inliers[o][0] for o in others])
            x1 = np.vstack([inliers[o][1] for o in others])
            gt_worse = bool(
                np.median(_sampson_mrad(R_gt, t_gt, x0, x1))
                > np.median(_sampson_mrad(R, t, x0, x1))
            )
    return PairResult(dataset, picked, gt_worse, errors[best_standalone], mismatch)


def agent_choices(tables: Path, predictions: Path) -> dict[str, tuple[list[str], str]]:
    """``dataset/pair -> (estimators run, estimator returned)`` for PoseAgent with the default
    policy, replayed over the tables exactly as ``poseagent eval`` does (out-of-fold ranker,
    step-by-step verifier replay from beside ``predictions`` when it is there)."""
    replay = predictions.parent / REPLAY_DIR
    result = build_inputs(tables, predictions, replay=replay if replay.is_dir() else None)
    inputs, routes = result["inputs"], result["learned"]
    outcome = run_policy(inputs, routes, FallbackConfig())
    assert outcome.chosen is not None
    names = inputs.estimators
    return {
        key: ([names[e] for e in routes[i, : outcome.executed[i]]], names[outcome.chosen[i]])
        for i, key in enumerate(result["keys"])
    }


def _auc5(values: Sequence[float]) -> str:
    return f"{pose_auc(values, [5.0])[0]:.3f}" if values else "–"


def report(results: list[PairResult], sets: Sequence[str], best: dict[str, str]) -> str:
    groups = {s: [r for r in results if r.dataset == s] for s in sets}
    groups["all"] = results
    strategies = [s for s in STRATEGIES if all(s in r.picked_errors for r in results)]
    lines = [
        "Selection AUC@5 on the sampled pairs (each strategy picks one table candidate per pair):",
        "",
        "| strategy | " + " | ".join(f"{name} ({len(g)})" for name, g in groups.items()) + " |",
        "|---" + "|---:" * len(groups) + "|",
    ]
    for strategy in strategies:
        label = strategy
        if strategy == BEST:
            label += f" ({', '.join(sorted(set(best.values())))})"
        cells = [_auc5([r.picked_errors[strategy] for r in g]) for g in groups.values()]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Pairs where the ground-truth pose explains the other estimators' inliers worse than the "
        "best standalone estimate does (median Sampson error), by that estimate's true error:",
        "",
        "| true error of the best standalone | pairs | GT explains the matches worse |",
        "|---|---:|---:|",
    ]
    for low, high in ERROR_BUCKETS_DEG:
        bucket = [
            r for r in results if r.gt_worse is not None and low <= r.best_standalone_error < high
        ]
        share = f"{np.mean([r.gt_worse for r in bucket]):.0%}" if bucket else "–"
        lines.append(f"| {low:g}–{high:g}° | {len(bucket)} | {share} |")
    mismatched = sum(r.pose_mismatch for r in results)
    lines += ["", f"Rerun poses that differ from the table's: {mismatched} of the candidates."]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tables", type=Path, default=Path("data/tables"))
    parser.add_argument("--data", type=Path, default=Path("../shared/data"))
    parser.add_argument("--set", dest="sets", action="append", required=True)
    parser.add_argument("--pairs-per-set", type=positive_int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", type=Path, default=Path("runs/verification_ceiling"))
    parser.add_argument("--predictions", type=Path, help="poseagent verify eval's predictions.csv")
    parser.add_argument(
        "--agent",
        action="store_true",
        help="also PoseAgent's choice (default policy, replayed from --predictions), as is "
        "and refined on the inliers of the estimators it ran",
    )
    parser.add_argument("--workers", type=positive_int, default=1)
    parser.add_argument(
        "--cached-only", action="store_true", help="analyse the cached pairs, run nothing"
    )
    parser.add_argument("--markdown", type=Path, help="also write the report here")
    args = parser.parse_args()
    if args.agent and args.predictions is None:
        parser.error("--agent replays PoseAgent from --predictions: pass it too")

    table = {s: read_table(args.tables / s / CANDIDATES_FILE) for s in args.sets}
    names = sorted({row["estimator"] for s in args.sets for row in table[s]})
    rows = {s: complete_pairs(table[s], names) for s in args.sets}
    samples = {s: sample_pairs(args.data, s, args.pairs_per_set, args.seed) for s in args.sets}
    if not args.cached_only:
        jobs = [(s, p, cache_path(args.cache, s, p)) for s in args.sets for p in samples[s]]
        collect(jobs, names, args.workers)

    predictions = load_predictions(args.predictions) if args.predictions else {}
    agent = agent_choices(args.tables, args.predictions) if args.agent else {}
    best = {s: set_figures(s, table[s], names, len(rows[s])).best_single.name for s in args.sets}
    results = []
    for s in args.sets:
        for pair in samples[s]:
            path = cache_path(args.cache, s, pair)
            if not path.exists() or pair.pair_id not in rows[s]:
                continue
            pair_rows = rows[s][pair.pair_id]
            key = f"{s}/{pair.pair_id}"
            predicted = (
                {n: max(predictions[(key, n)]) for n in pair_rows if (key, n) in predictions}
                if predictions
                else None
            )
            with np.load(path) as stored:
                result = analyse_pair(
                    s, pair, dict(stored), pair_rows, best[s], predicted, agent.get(key)
                )
            if result is not None:
                results.append(result)
    if not results:
        print("no cached pairs to analyse", file=sys.stderr)
        return 1
    text = report(results, args.sets, best)
    print(text)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        command = " ".join([".venv/bin/python", "benchmarks/" + Path(__file__).name, *sys.argv[1:]])
        args.markdown.write_text(f"`{command}`\n\n{text}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
