"""The VLM ranker: a vision-language model orders the candidate estimators for one pair.

The model gets both images (downscaled), the pair's profile as compact JSON, and a system prompt
rendered from ``prompts/vlm_ranker_system.j2`` that explains every candidate (description and
traits from the estimator registry) and every feature by group (from the feature schema). It must
answer ``{"ranking": [every candidate exactly once, best first]}``.

Anything else (not JSON, an unknown name, a repeat, an omission, a refusal) gets ONE repair turn
that tells the model what was wrong; if that answer is still unusable, or a call fails for good
(e.g. time-outs after retries), the route is the fixed order. Every call, its usage and cost, and
every validation error land in the Route's ``details``, which the orchestrator records in the
``rank`` decision.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from functools import cache
from typing import Any

from agentkit.messages import Block, Message, TextBlock
from agents.vlm.client import VLMCallError, VLMClient, VLMError, VLMResponse
from policies.route import Route, RouteContext, RoutePlanner, route_from_scores
from prompts import render
from tools.profilers.schema import describe_features

_FENCE = re.compile(r"^```(?:json)?\s*|\s*```$", re.IGNORECASE)


class RankingError(ValueError):
    """Why an answer is not a valid ranking (the text goes back to the model verbatim)."""


@cache
def candidate_descriptions(candidates: tuple[str, ...]) -> tuple[dict[str, str], ...]:
    """Name, description and traits of each candidate, from the estimator registry (cached:
    building an estimator object loads nothing, but it is still not free)."""
    from tools.estimators.registry import create_estimator

    described = []
    for name in candidates:
        estimator = create_estimator(name)
        traits = ", ".join(f"{k}={v}" for k, v in estimator.traits.items())
        described.append({"name": name, "description": estimator.description, "traits": traits})
    return tuple(described)


def system_prompt(candidates: Sequence[str]) -> str:
    """The ranker's system prompt for these candidates (strict template rendering)."""
    names = list(candidates)
    return render(
        "vlm_ranker_system.j2",
        candidates=list(candidate_descriptions(tuple(names))),
        feature_descriptions=describe_features("all"),
        example_ranking=", ".join(json.dumps(n) for n in names[:2]) + ", ...",
        candidate_names=", ".join(names),
    )


def profile_json(features: dict[str, float | None]) -> str:
    """The profile as compact JSON: 4 significant digits are plenty for a model, and halve it."""
    compact = {k: (None if v is None else float(f"{v:.4g}")) for k, v in features.items()}
    return json.dumps(compact, separators=(",", ":"), allow_nan=False)


def parse_ranking(text: str, candidates: Sequence[str]) -> list[str]:
    """The ranking in ``text``, or :class:`RankingError` saying exactly what is wrong."""
    stripped = _FENCE.sub("", text.strip()).strip()
    try:
        payload = json.loads(stripped)
    except json.JSONDecodeError as first:
        # Models sometimes wrap the object in prose: take the outermost braces, once.
        start, end = stripped.find("{"), stripped.rfind("}")
        if start < 0:
            raise RankingError("the answer is not JSON (no JSON object found)") from None
        if end <= start:
            raise RankingError(
                f"the answer is not valid JSON ({first.msg} at char {first.pos})"
            ) from first
        try:
            payload = json.loads(stripped[start : end + 1])
        except json.JSONDecodeError as e:
            raise RankingError(f"the answer is not valid JSON ({e.msg} at char {e.pos})") from e
    if not isinstance(payload, dict) or "ranking" not in payload:
        raise RankingError('the answer is not an object with a "ranking" key')
    ranking = payload["ranking"]
    if not isinstance(ranking, list) or not all(isinstance(n, str) for n in ranking):
        raise RankingError('"ranking" must be a list of estimator names (strings)')
    problems = []
    unknown = [n for n in ranking if n not in candidates]
    if unknown:
        problems.append(f"unknown names {unknown}")
    repeated = sorted({n for n in ranking if ranking.count(n) > 1})
    if repeated:
        problems.append(f"repeated names {repeated}")
    missing = [n for n in candidates if n not in ranking]
    if missing:
        problems.append(f"missing names {missing}")
    if problems:
        raise RankingError("the ranking has " + "; ".join(problems))
    return list(ranking)


class VLMRanker:
    """A :class:`~policies.route.RoutePlanner` that asks a VLM for the route.

    ``fallback`` orders the candidates when the model's answer is unusable after the repair
    turn (default: the candidates' registry order as a :class:`FixedOrderPlanner`).
    """

    name = "vlm"

    def __init__(self, client: VLMClient, fallback: RoutePlanner | None = None) -> None:
        self.client = client
        self.fallback = fallback

    def config(self) -> dict[str, Any]:
        fallback = None
        if self.fallback is not None:
            fallback = {"name": self.fallback.name, **self.fallback.config()}
        return {
            "client": self.client.config.record(),
            "transport": self.client.transport.name,
            "fallback": fallback or "candidate order",
        }

    def plan(self, context: RouteContext) -> Route:
        candidates = list(context.candidates)
        details: dict[str, Any] = {"model": self.client.config.model, "calls": [], "images": []}
        try:
            system = system_prompt(candidates)
            content: list[Block] = []
            for path in context.images[:2]:
                block, sent = self.client.image(path)
                content.append(block)
                details["images"].append(sent.model_dump())
        except (VLMError, ValueError) as e:
            return self._fall_back(context, details, f"could not build the prompt: {e}")
        # The images count only when both are there: one image says nothing about a pose.
        if len(content) < 2:
            content, details["images"] = [], []
        content.append(
            TextBlock(
                text=render(
                    "vlm_ranker_user.j2",
                    pair_id=context.pair_id,
                    num_images=len(content),
                    long_side=self.client.config.image_long_side,
                    profile_json=profile_json(context.features),
                    num_candidates=len(candidates),
                )
            )
        )
        messages = [Message(role="user", content=content)]
        problem = ""
        for turn in (1, 2):
            try:
                response = self.client.complete(system=system, messages=messages)
            except VLMCallError as e:
                details["calls"].append({"turn": turn, **e.record()})
                return self._fall_back(context, details, f"VLM call failed: {e.message}")
            call: dict[str, Any] = {"turn": turn, **response.record()}
            details["calls"].append(call)
            try:
                ranking = self._validate(response, candidates)
            except RankingError as e:
                problem = str(e)
                call["error"] = problem
                if turn == 1:
                    # The repair turn shows the model its own answer and what was wrong with it.
                    repair = render(
                        "vlm_ranker_repair.j2",
                        problem=problem,
                        candidate_names=", ".join(candidates),
                    )
                    messages = [
                        *messages,
                        Message.assistant(response.text or "(no text)"),
                        Message.user(repair),
                    ]
                continue
            details["outcome"] = "vlm" if turn == 1 else "vlm_after_repair"
            self._totals(details)
            scores = {name: float(len(ranking) - i) for i, name in enumerate(ranking)}
            reason = "VLM ranking" if turn == 1 else f"VLM ranking after one repair ({problem})"
            return route_from_scores(scores, candidates, reason).model_copy(
                update={"details": details}
            )
        return self._fall_back(context, details, f"invalid VLM ranking after one repair: {problem}")

    @staticmethod
    def _validate(response: VLMResponse, candidates: Sequence[str]) -> list[str]:
        if response.refused:
            raise RankingError("the model refused to answer (stop_reason=refusal)")
        return parse_ranking(response.text, candidates)

    def _fall_back(self, context: RouteContext, details: dict[str, Any], why: str) -> Route:
        from policies.fixed_order import FixedOrderPlanner

        fallback = self.fallback or FixedOrderPlanner(context.candidates)
        route = fallback.plan(context)
        details["outcome"] = "fallback"
        details["fallback"] = {"name": fallback.name, "reason": route.reason}
        self._totals(details)
        return route.model_copy(update={"reason": f"{why}; fixed order", "details": details})

    @staticmethod
    def _totals(details: dict[str, Any]) -> None:
        usages = [c["usage"] for c in details["calls"] if "usage" in c]
        details["usage"] = {
            "calls": len(usages),
            "input_tokens": sum(u["input_tokens"] for u in usages),
            "output_tokens": sum(u["output_tokens"] for u in usages),
            "cost_usd": round(sum(u["cost_usd"] for u in usages), 6),
        }
