"""Estimators as typed agent tools: ``estimate_<name>``.

The tool's JSON schema comes from :class:`EstimateInput`. Correspondences are bulky, so they
are kept out of tool results (and therefore out of traces) unless the caller asks: they are
always stashed in the run's ``ctx.cache[f"correspondences/{name}"]`` for later tools (e.g. a
verifier) to reuse.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, field_validator

from agentkit.tool import Tool, ToolContext
from tools.core.candidate import Correspondences, PoseCandidate
from tools.core.images import ImageLoadError, load_rgb
from tools.core.pose import Intrinsics, Matrix3
from tools.estimators.base import Estimator
from tools.estimators.registry import DEFAULT_ESTIMATORS, create_estimator

CORRESPONDENCES_CACHE_PREFIX = "correspondences/"


def correspondences_key(estimator: str) -> str:
    """The ``ctx.cache`` key an estimator tool stashes its correspondences under."""
    return f"{CORRESPONDENCES_CACHE_PREFIX}{estimator}"


class EstimateInput(BaseModel):
    """Arguments of an ``estimate_<name>`` tool."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    image0: str = Field(description="path of image 0")
    image1: str = Field(description="path of image 1")
    K0: Matrix3 = Field(description="3x3 intrinsics of image 0, pixels of the file as given")
    K1: Matrix3 = Field(description="3x3 intrinsics of image 1, pixels of the file as given")
    return_correspondences: bool = Field(
        False, description="include the matched pixels in the result (large)"
    )

    @field_validator("K0", "K1")
    @classmethod
    def _valid_intrinsics(cls, value: list[list[float]]) -> list[list[float]]:
        Intrinsics(K=value)
        return value


class EstimateOutput(BaseModel):
    """Result of an ``estimate_<name>`` tool: the candidate pose, and matches if asked for."""

    model_config = ConfigDict(frozen=True)

    candidate: PoseCandidate
    correspondences: Correspondences | None = None


class EstimateTool(Tool[EstimateInput, EstimateOutput]):
    """One estimator as a tool named ``estimate_<estimator name>``."""

    input_model: ClassVar[type[BaseModel]] = EstimateInput
    output_model: ClassVar[type[BaseModel]] = EstimateOutput

    def __init__(self, estimator: Estimator[Any]) -> None:
        traits = ", ".join(f"{key}={value}" for key, value in estimator.traits.items())
        super().__init__(
            f"estimate_{estimator.name}",
            f"{estimator.description} Returns cam1_from_cam0 or a failure status. "
            f"Traits: {traits}.",
        )
        self.estimator = estimator

    def run(self, args: EstimateInput, ctx: ToolContext) -> EstimateOutput:
        """Read both images, estimate with the run's seed, stash the correspondences."""
        try:
            image0, image1 = load_rgb(args.image0), load_rgb(args.image1)
        except ImageLoadError as e:
            candidate = PoseCandidate(
                estimator=self.estimator.name, status="failed", message=str(e)
            )
            return EstimateOutput(candidate=candidate)
        result = self.estimator.estimate(image0, image1, args.K0, args.K1, seed=ctx.seed)
        if result.correspondences is not None:
            ctx.cache[correspondences_key(self.estimator.name)] = result.correspondences
        return EstimateOutput(
            candidate=result.candidate,
            correspondences=result.correspondences if args.return_correspondences else None,
        )


def estimator_tools(names: Iterable[str] | None = None, **overrides: Any) -> list[EstimateTool]:
    """Tools for ``names`` (default: :data:`DEFAULT_ESTIMATORS`), in that order."""
    return [
        EstimateTool(create_estimator(name, **overrides))
        for name in (DEFAULT_ESTIMATORS if names is None else names)
    ]
