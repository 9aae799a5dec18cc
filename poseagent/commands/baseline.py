"""``poseagent baseline``: the VLM baselines on a data set, with PoseAgent's outputs.

``vlm-ranker``: the VLM orders the estimators, the first working one answers (no verifier);
``vlm-ranker-verified``: the same route under PoseAgent's verifier and fallback policy;
``vlm-coder``: the model writes and runs sandboxed Python to estimate the pose itself.

Each writes ``results.jsonl``, ``traces/`` and ``summary.md`` exactly as ``poseagent run --data``
does, so the rows drop into the comparison. Before any call it prints how many calls the run
makes and an estimated cost, and asks for confirmation above ``--confirm-above`` dollars
(``--yes`` skips the question; with no terminal on stdin, or under CI, it refuses without it).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from agents.pose_agent import AgentResult
from agents.sandbox import SandboxLimits
from agents.vlm.client import (
    API_KEY_ENV,
    MODEL_ENV,
    AnthropicTransport,
    MissingAPIKeyError,
    Transport,
    VLMClient,
    downscaled_size,
    estimate_cost,
    image_tokens,
    resolve_model,
)
from poseagent.commands.run import (
    add_batch_output_options,
    batch_line,
    earlier_results,
    load_batch,
    run_batch,
    write_summary,
)
from poseagent.errors import CommandError
from tools.core.argtypes import positive_float, positive_int
from tools.core.pair import ImagePair

BASELINES = ("vlm-ranker", "vlm-ranker-verified", "vlm-coder")
DEFAULT_ESTIMATORS = "sift,orb_teblid"
DEFAULT_OUT = Path("runs/baseline")
DEFAULT_CONFIRM_ABOVE_USD = 1.0

# Rough token sizes for the cost estimate (counted on the rendered prompts of this version).
_RANKER_OUTPUT_TOKENS = 150
_CODER_TURN_OUTPUT_TOKENS = 900
_CODER_TURN_GROWTH_TOKENS = 1500  # each turn adds code + its output to the conversation


# The backoff's sleep, module-level so tests of retries take no time.
sleep: Callable[[float], None] = time.sleep


def make_transport() -> Transport:
    """The real transport (raises MissingAPIKeyError); tests replace this function."""
    return AnthropicTransport()


class _Runner(Protocol):
    def run(self, pair: ImagePair, trace_path: str | Path | None = None) -> AgentResult: ...


def _estimate(
    args: argparse.Namespace, pairs: list[ImagePair], system_tokens: int
) -> tuple[int, int, float]:
    """(calls, worst-case calls, estimated USD) before running anything."""
    width, height = 640, 480
    if pairs:
        import cv2

        image = cv2.imread(str(pairs[0].image0))
        if image is not None:
            height, width = image.shape[:2]
    per_image = image_tokens(*downscaled_size(width, height, args.image_long_side))
    base = system_tokens + 2 * per_image + 300
    model = resolve_model(args.model)
    if args.baseline == "vlm-coder":
        turns = args.max_turns
        calls, worst = len(pairs) * min(turns, 4), len(pairs) * turns
        tokens_in = sum(base + k * _CODER_TURN_GROWTH_TOKENS for k in range(min(turns, 4)))
        per_pair = estimate_cost(model, tokens_in, min(turns, 4) * _CODER_TURN_OUTPUT_TOKENS)
    else:
        calls, worst = len(pairs), 2 * len(pairs)  # a repair turn doubles a pair's calls
        per_pair = estimate_cost(model, base, _RANKER_OUTPUT_TOKENS)
    return calls, worst, per_pair * len(pairs)


def _system_tokens(args: argparse.Namespace, estimators: list[str]) -> int:
    if args.baseline == "vlm-coder":
        return 800
    from policies.vlm_ranker import system_prompt

    return len(system_prompt(estimators)) // 3  # ~3 characters per token for this prose + JSON


def _confirm(args: argparse.Namespace, cost: float) -> None:
    if args.yes or cost <= args.confirm_above:
        return
    question = f"estimated cost ${cost:.2f} is above ${args.confirm_above:.2f}"
    if os.environ.get("CI") or not sys.stdin or not sys.stdin.isatty():
        raise CommandError(f"{question}; refusing without a terminal: pass --yes to run anyway")
    answer = input(f"{question}. Proceed? [y/N] ").strip().lower()
    if answer not in ("y", "yes"):
        raise CommandError("cancelled")


def _runner(args: argparse.Namespace, client: VLMClient, estimators: list[str]) -> _Runner:
    if args.baseline == "vlm-coder":
        from agents.vlm_coder import CoderConfig, VLMCoder

        limits = SandboxLimits(wall_time_s=args.sandbox_time, cpu_time_s=int(args.sandbox_time))
        config = CoderConfig(max_turns=args.max_turns, total_time_s=args.total_time, sandbox=limits)
        return VLMCoder(client, config)
    from agents.pose_agent import PoseAgent

    verifier = "geometric" if args.baseline == "vlm-ranker-verified" else None
    try:
        return PoseAgent.from_pretrained(
            planner="vlm",
            verifier=verifier,
            estimators=estimators,
            tool_time_limit_s=args.tool_time_limit,
            planner_options={"client": client, "order": estimators},
        )
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(str(e)) from e


def dispatch(
    args: argparse.Namespace, transport_factory: Callable[[], Transport] | None = None
) -> int:
    factory = transport_factory or make_transport
    try:
        transport = factory()
    except MissingAPIKeyError as e:
        raise CommandError(e.message) from e
    dataset = load_batch(args.data)
    pairs = list(dataset.pairs[: args.limit] if args.limit else dataset.pairs)
    estimators = [n for n in args.estimators.split(",") if n]
    client = VLMClient.from_env(
        args.model,
        transport=transport,
        sleep=lambda seconds: sleep(seconds),  # looked up per call: tests replace it
        timeout_s=args.timeout,
        image_long_side=args.image_long_side,
    )
    done = earlier_results(args.out, resume=args.resume, overwrite=args.overwrite)
    todo = [pair for pair in pairs if pair.pair_id not in done]
    calls, worst, cost = _estimate(args, todo, _system_tokens(args, estimators))
    print(
        f"{args.baseline} on {len(todo)} pairs with {client.config.model}: about {calls} calls "
        f"(at most {worst}), estimated cost ${cost:.2f}"
    )
    _confirm(args, cost)
    runner = _runner(args, client, estimators)
    start = time.perf_counter()
    results = run_batch(
        lambda pair, trace: runner.run(pair, trace_path=trace),
        dataset,
        pairs,
        args.out,
        args.quiet,
        done,
    )
    usage = client.usage
    header = [
        f"# PoseAgent run on `{dataset.name}` ({args.baseline}, {client.config.model})",
        "",
        batch_line(results, done, time.perf_counter() - start, args.out),
        f"VLM calls: {usage.calls}; tokens in/out: {usage.input_tokens}/{usage.output_tokens}; "
        f"estimated cost ${usage.cost_usd:.4f} (transport: {client.transport.name}).",
    ]
    write_summary(args.out, header, results)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "baseline",
        help="run a VLM baseline on a data set (needs ANTHROPIC_API_KEY)",
        description=f"Needs {API_KEY_ENV} in the environment. The model is --model, else "
        f"${MODEL_ENV}, else the built-in default.",
    )
    parser.add_argument("baseline", choices=BASELINES)
    parser.add_argument("--data", type=Path, required=True, help="a pairs.jsonl data-set folder")
    parser.add_argument("--limit", type=positive_int, help="only the first N pairs")
    parser.add_argument("--model", help=f"model name (default: ${MODEL_ENV} or the built-in one)")
    parser.add_argument("--yes", action="store_true", help="run without asking about the cost")
    parser.add_argument(
        "--confirm-above",
        type=float,
        default=DEFAULT_CONFIRM_ABOVE_USD,
        help=f"ask before runs estimated above this many USD (default {DEFAULT_CONFIRM_ABOVE_USD})",
    )
    parser.add_argument(
        "--estimators",
        default=DEFAULT_ESTIMATORS,
        help=f"candidates of the ranker baselines (default: {DEFAULT_ESTIMATORS})",
    )
    parser.add_argument(
        "--image-long-side", type=positive_int, default=768, help="px sent to the model"
    )
    parser.add_argument("--timeout", type=positive_float, default=60.0, help="seconds per VLM call")
    parser.add_argument(
        "--max-turns", type=positive_int, default=8, help="vlm-coder: model turns per pair"
    )
    parser.add_argument(
        "--total-time", type=positive_float, default=600.0, help="vlm-coder: seconds per pair"
    )
    parser.add_argument(
        "--sandbox-time",
        type=positive_float,
        default=60.0,
        help="vlm-coder: seconds per run_python",
    )
    parser.add_argument("--tool-time-limit", type=positive_float, default=120.0)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    add_batch_output_options(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=dispatch)
