"""The profiling-tool contract: typed input, schema-generated output models, shared images.

A profiler is an agentkit :class:`~agentkit.tool.Tool` named ``profile_*``. Its input names the
pair (:class:`ProfileInput`); its output model is generated from the feature schema
(:func:`feature_output_model`): one float field per feature the tool owns (NaN when not
computable), plus ``status`` and ``message``. Generating it keeps :mod:`tools.profilers.schema`
the one list of names, while each tool still has its own typed output model and JSON schema.

Subclasses implement :meth:`ProfilerTool.compute` on :class:`~tools.profilers.images.PairImages`
that :meth:`ProfilerTool.run` takes from the run's cache (or loads once and stores there).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, create_model

from agentkit.tool import Tool, ToolContext
from tools.core.pose import Matrix3
from tools.profilers import cache
from tools.profilers.images import PROFILE_LONG_SIDE, PairImages, load_pair
from tools.profilers.schema import FEATURES_BY_NAME, CrossView, tool_feature_names

ProfileStatus = Literal["ok", "degenerate", "unavailable", "failed"]
"""``ok``: features computed; ``degenerate``: the input gives too little evidence for some of
them (e.g. no matches), which are NaN; ``unavailable``: a model or weights are absent;
``failed``: the tool raised, all its features are NaN (set by the agent)."""

NAN = float("nan")


class ProfileInput(BaseModel):
    """Which pair to profile. Image paths are files; K0/K1 are in pixels of those files."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    image0: str = Field(description="path of image 0")
    image1: str = Field(description="path of image 1")
    K0: Matrix3 = Field(description="3x3 intrinsics of image 0, pixels of the file")
    K1: Matrix3 = Field(description="3x3 intrinsics of image 1, pixels of the file")
    long_side: int = Field(
        PROFILE_LONG_SIDE, ge=64, le=4096, description="long side, px, the profile is computed at"
    )


class ProfileOutput(BaseModel):
    """Base of every generated profiler output model: status, message and float features."""

    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="null")

    feature_names: ClassVar[tuple[str, ...]] = ()

    status: ProfileStatus = "ok"
    message: str = ""

    def features(self) -> dict[str, float]:
        """Feature name → value (NaN where not computable), in schema order."""
        return {name: float(getattr(self, name)) for name in self.feature_names}


def feature_output_model(tool: str, class_name: str) -> type[ProfileOutput]:
    """Generate ``tool``'s output model from the schema: one described float field a feature."""
    names = tuple(tool_feature_names(tool))
    fields: dict[str, Any] = {
        name: (float, Field(NAN, description=FEATURES_BY_NAME[name].description)) for name in names
    }
    model: type[ProfileOutput] = create_model(class_name, __base__=ProfileOutput, **fields)
    model.feature_names = names
    model.__doc__ = f"Features of ``{tool}`` (generated from the feature schema)."
    return model


@dataclass
class ProfileResult:
    """What :meth:`ProfilerTool.compute` returns: values for (some of) the tool's features."""

    values: dict[str, float] = field(default_factory=dict)
    status: ProfileStatus = "ok"
    message: str = ""


def finite_or_nan(value: float | np.floating[Any] | None) -> float:
    """A plain float, NaN for None/inf: features are NaN when not computable, never inf."""
    if value is None:
        return NAN
    number = float(value)
    return number if math.isfinite(number) else NAN


def combine_views(
    first: dict[str, float], second: dict[str, float], cross: dict[str, CrossView] | None = None
) -> dict[str, float]:
    """Per-image values → ``base_0``, ``base_1`` and the cross-view ``base_<kind>`` feature.

    ``cross`` maps a base name to its cross-view kind (default ``absdiff``); the kinds are the
    schema's, so the names this produces are exactly those :func:`schema._per_image` declared.
    """
    kinds = cross or {}
    values: dict[str, float] = {}
    for base, a in first.items():
        b = second[base]
        values[f"{base}_0"], values[f"{base}_1"] = a, b
        kind = kinds.get(base, "absdiff")
        if kind == "absdiff":
            values[f"{base}_absdiff"] = abs(b - a)
        elif kind == "abslogratio":
            values[f"{base}_abslogratio"] = abs(math.log((b + 1) / (a + 1)))
        elif kind == "mean":
            values[f"{base}_mean"] = (a + b) / 2
        else:
            values[f"{base}_min"] = min(a, b)
    return values


def pair_images(args: ProfileInput, ctx: ToolContext) -> PairImages:
    """The pair's images from the run cache, decoding and caching them on first use."""
    source = (args.image0, args.image1, args.long_side)
    images = ctx.cache.get(cache.IMAGES)
    if not isinstance(images, PairImages) or images.source != source:
        # A new pair: what earlier tools left for the previous one must not leak into this one.
        cache.clear_profile_entries(ctx.cache)
        images = load_pair(
            args.image0, args.image1, np.asarray(args.K0), np.asarray(args.K1), args.long_side
        )
        ctx.cache[cache.IMAGES] = images
    return images


class ProfilerTool(Tool[ProfileInput, ProfileOutput]):
    """A ``profile_*`` tool. Subclasses set ``tool_name``, ``output_model`` (generated with
    :func:`feature_output_model`), optionally ``requires``, and implement :meth:`compute`.

    ``requires`` names tools whose cache entries this one reads when present (e.g. the
    appearance tool pools XFeat descriptors): an agent runs them first, so a feature's value does
    not depend on which groups were asked for.
    """

    input_model = ProfileInput
    output_model: ClassVar[type[ProfileOutput]]
    tool_name: ClassVar[str]
    requires: ClassVar[tuple[str, ...]] = ()

    def __init__(self, description: str) -> None:
        super().__init__(self.tool_name, description)

    @property
    def feature_names(self) -> tuple[str, ...]:
        return self.output_model.feature_names

    def setup(self) -> None:
        """Load models once (idempotent); a no-op for OpenCV-only tools."""

    @abstractmethod
    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        """Measure the tool's features on the pair; missing names become NaN."""

    def run(self, args: ProfileInput, ctx: ToolContext) -> ProfileOutput:
        return self.profile(pair_images(args, ctx), ctx)

    def profile(self, images: PairImages, ctx: ToolContext) -> ProfileOutput:
        """:meth:`compute` on already-loaded images, published to the run's feature dict."""
        result = self.compute(images, ctx)
        unknown = sorted(set(result.values) - set(self.feature_names))
        if unknown:
            raise ValueError(f"tool '{self.name}' produced features outside its schema: {unknown}")
        output = self.make_output(result.values, result.status, result.message)
        cache.published_features(ctx.cache).update(output.features())
        return output

    def make_output(
        self, values: dict[str, float], status: ProfileStatus, message: str = ""
    ) -> ProfileOutput:
        clean = {name: finite_or_nan(value) for name, value in values.items()}
        return self.output_model(status=status, message=message, **clean)

    def nan_output(self, status: ProfileStatus, message: str) -> ProfileOutput:
        """Every feature NaN, with the reason (used when the tool could not run at all)."""
        return self.make_output({}, status, message)
