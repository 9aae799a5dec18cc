"""The ONE list of route planners by name; command-line ``--planner`` choices come from here.

=========  ================================================================  ===============
name       planner                                                           needs
=========  ================================================================  ===============
learned    :class:`~policies.learned_ranker.LearnedRanker` (shipped model)    a model file
fixed      :class:`~policies.fixed_order.FixedOrderPlanner` (win-rate order)  (model metadata)
random     :class:`~policies.random_order.RandomPlanner` (seeded per pair)    –
oracle     :class:`~policies.oracle.OraclePlanner` (evaluation only)          ground truth
vlm        :class:`~policies.vlm_ranker.VLMRanker` (a vision-language model)  ANTHROPIC_API_KEY
=========  ================================================================  ===============

Factories import their planner lazily, so listing names never loads XGBoost. Each factory takes
keyword options and ignores none silently: an option a planner does not take is an error.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from policies.route import RoutePlanner

if TYPE_CHECKING:  # the runtime imports are deferred: they load XGBoost, OpenCV
    from agents.vlm.client import VLMClient
    from policies.learned_ranker import Unseen


@dataclass(frozen=True)
class PlannerSpec:
    """A named route planner: ``factory(**options)`` builds it."""

    name: str
    description: str
    factory: Callable[..., RoutePlanner]
    evaluation_only: bool = False


def _learned(model: str | Path | None = None, unseen: Unseen = "last") -> RoutePlanner:
    from policies.learned_ranker import LearnedRanker

    return LearnedRanker.from_pretrained(model, unseen=unseen)


def _fixed(order: Sequence[str] | None = None, model: str | Path | None = None) -> RoutePlanner:
    """The given order, else the win-rate order of the (shipped) model's training data."""
    from policies.fixed_order import FixedOrderPlanner

    if order is None:
        from policies.learned_ranker import RankerMetadata, resolve_model_paths

        _, meta_path = resolve_model_paths(model)
        if not meta_path.is_file():
            raise FileNotFoundError(
                f"no order given and no ranker metadata at {meta_path} "
                "to take the training win-rate order from"
            )
        metadata = RankerMetadata.model_validate_json(meta_path.read_text(encoding="utf-8"))
        order = metadata.fixed_order or metadata.estimators
    return FixedOrderPlanner(order)


def _random(seed: int = 0) -> RoutePlanner:
    from policies.random_order import RandomPlanner

    return RandomPlanner(seed=seed)


def _oracle(
    tables: Sequence[str | Path] | None = None, errors: dict[str, dict[str, float]] | None = None
) -> RoutePlanner:
    from policies.oracle import OraclePlanner

    if errors is not None:
        return OraclePlanner(errors)
    if not tables:
        raise ValueError(
            "the oracle is evaluation only: give it candidate tables with ground "
            "truth (tables=[...]) or an errors mapping"
        )
    return OraclePlanner.from_candidate_tables(tables)


def _vlm(
    client: VLMClient | None = None,
    model: str | None = None,
    order: Sequence[str] | None = None,
) -> RoutePlanner:
    """The VLM ranker; ``client`` (tests inject one with a fake transport) or a real client for
    ``model``. Its fallback is the fixed order: ``order``, else the training win-rate order when
    the ranker metadata is shipped, else the candidates' registry order."""
    from agents.vlm.client import MissingAPIKeyError, VLMClient
    from policies.vlm_ranker import VLMRanker

    fallback: RoutePlanner | None
    try:
        fallback = _fixed(order)
    except (FileNotFoundError, ImportError, ValueError):
        fallback = None  # no order and no shipped metadata: the candidates' own order
    if client is None:
        try:
            client = VLMClient.from_env(model)
        except MissingAPIKeyError as e:
            # A ValueError is what command lines report as a one-line error.
            raise ValueError(e.message) from e
    return VLMRanker(client, fallback=fallback)


PLANNERS: tuple[PlannerSpec, ...] = (
    PlannerSpec("learned", "XGBoost ranker over the pair profile (the shipped model)", _learned),
    PlannerSpec("fixed", "the same order for every pair: training win rate", _fixed),
    PlannerSpec("random", "a random order per pair, seeded by the pair id", _random),
    PlannerSpec(
        "oracle", "ground-truth best first (evaluation only)", _oracle, evaluation_only=True
    ),
    PlannerSpec("vlm", "a vision-language model ranks from the images and the profile", _vlm),
)


def planner_names(include_evaluation_only: bool = True) -> list[str]:
    """Registered planner names, in registry order."""
    return [spec.name for spec in PLANNERS if include_evaluation_only or not spec.evaluation_only]


def planner_spec(name: str) -> PlannerSpec:
    for spec in PLANNERS:
        if spec.name == name:
            return spec
    raise ValueError(f"unknown route planner '{name}' (known: {', '.join(planner_names())})")


def create_planner(name: str, **options: Any) -> RoutePlanner:
    """Build the planner registered as ``name`` with its keyword ``options``."""
    return planner_spec(name).factory(**options)
