"""The profiling agent: runs the ``profile_*`` tools on a pair and returns one flat profile.

The images are decoded once (at 640 px long side, K scaled) and shared with every tool through
the run context (``profile/images``); intermediate results the tools leave there (matches,
descriptors, rotations; see :mod:`tools.profilers.cache`) stay in the context for the estimators
and the verifier of the same run. A tool that raises costs only its own features, which are NaN,
with the reason recorded: profiling never crashes a run.

Usage::

    agent = ProfilingAgent(groups="all")
    profile = agent.profile_pair(pair)            # or .profile(path0, path1, K0, K1)
    profile.features["xfeat_overlap_min"], profile.timings_s["total"]
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, field_serializer, field_validator

from agentkit.tool import Tool, ToolContext
from tools.core.images import ImageLoadError
from tools.core.pair import ImagePair
from tools.profilers import cache
from tools.profilers.base import NAN, ProfileInput, ProfileOutput, ProfilerTool, ProfileStatus
from tools.profilers.images import PROFILE_LONG_SIDE, PairImages, load_pair, pair_from_arrays
from tools.profilers.registry import default_profilers
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names


class PairProfile(BaseModel):
    """One pair's profile.

    ``features``: every feature of the selected groups, in schema order, NaN where not
    computable (serialised as JSON ``null``); ``tools_run``: tool names in run order;
    ``timings_s``: seconds per tool plus ``load`` (decoding and resizing) and ``total``;
    ``status``: each tool's status; ``reasons``: why a tool's features are (partly) NaN, for
    every tool whose status is not ``ok`` (and ``load`` when the images could not be read).
    """

    model_config = ConfigDict(frozen=True, ser_json_inf_nan="null")

    features: dict[str, float]
    tools_run: list[str]
    timings_s: dict[str, float]
    status: dict[str, ProfileStatus]
    reasons: dict[str, str]
    groups: list[str]
    schema_version: int = FEATURE_SCHEMA_VERSION

    @field_validator("features", mode="before")
    @classmethod
    def _null_is_nan(cls, value: Any) -> Any:
        # JSON has no NaN: a profile read back from JSON carries null where it had NaN.
        if isinstance(value, dict):
            return {name: NAN if v is None else v for name, v in value.items()}
        return value

    def vector(self, names: Sequence[str] | None = None) -> np.ndarray:
        """(F,) float64 feature vector in ``names`` order (default: this profile's order)."""
        order = list(self.features) if names is None else list(names)
        return np.array([self.features.get(name, NAN) for name in order], dtype=np.float64)

    @field_serializer("features", when_used="json")
    def _nan_is_null(self, features: dict[str, float]) -> dict[str, float | None]:
        # Also in model_dump(mode="json"), which agentkit uses for tool outputs and traces
        # (ser_json_inf_nan only covers model_dump_json).
        return {name: None if math.isnan(value) else value for name, value in features.items()}

    def json_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with NaN features as None."""
        return self.model_dump(mode="json")


def _run_order(tools: Sequence[ProfilerTool]) -> list[ProfilerTool]:
    """A stable order in which every tool comes after the tools it requires (if present)."""
    by_name = {tool.name: tool for tool in tools}
    ordered: list[ProfilerTool] = []
    placed: set[str] = set()

    def place(tool: ProfilerTool, path: tuple[str, ...]) -> None:
        if tool.name in placed:
            return
        if tool.name in path:
            raise ValueError(f"profiling tools require each other in a cycle: {path}")
        for required in tool.requires:
            if required in by_name:
                place(by_name[required], (*path, tool.name))
        placed.add(tool.name)
        ordered.append(tool)

    for tool in tools:
        place(tool, ())
    return ordered


class ProfilingAgent:
    """Runs profiling tools for the features of ``groups`` (``scene``/``geometry``/``all`` or a
    list of group names) and assembles a :class:`PairProfile`.

    Only tools that produce a selected feature run, plus the tools they require, so a feature
    has the same value whichever groups are selected. ``tools`` defaults to
    :func:`~tools.profilers.registry.default_profilers`.
    """

    def __init__(
        self,
        tools: Sequence[ProfilerTool] | None = None,
        groups: str | Iterable[str] = "all",
        *,
        long_side: int = PROFILE_LONG_SIDE,
    ) -> None:
        self.groups = [groups] if isinstance(groups, str) else list(groups)
        self.feature_names = feature_names(self.groups)
        wanted = set(self.feature_names)
        candidates = list(default_profilers() if tools is None else tools)
        names = [tool.name for tool in candidates]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate profiling tools: {names}")
        by_name = {tool.name: tool for tool in candidates}
        selected = {tool.name for tool in candidates if wanted & set(tool.feature_names)}
        pending = list(selected)
        while pending:
            for required in by_name[pending.pop()].requires:
                if required in by_name and required not in selected:
                    selected.add(required)
                    pending.append(required)
        self.tools = _run_order([tool for tool in candidates if tool.name in selected])
        self.long_side = long_side
        self._set_up = False

    def setup(self) -> None:
        """Load every tool's models (idempotent). Runs before the first pair's timer starts, so
        profile timings never include model loading. A tool whose setup raises is left to fail
        (and be recorded) when it runs."""
        if self._set_up:
            return
        for tool in self.tools:
            # A failing setup is recorded per pair by _run_tool; it must not crash the agent.
            with contextlib.suppress(Exception):
                tool.setup()
        self._set_up = True

    def profile(
        self, image0: str, image1: str, K0: Any, K1: Any, ctx: ToolContext | None = None
    ) -> PairProfile:
        """Profile two image files; ``K0``/``K1`` are 3×3 in pixels of the files."""
        K0, K1 = np.asarray(K0, dtype=np.float64), np.asarray(K1, dtype=np.float64)
        return self._run(lambda: load_pair(image0, image1, K0, K1, self.long_side), ctx)

    def profile_pair(self, pair: ImagePair, ctx: ToolContext | None = None) -> PairProfile:
        """Profile a data-set pair."""
        return self.profile(str(pair.image0), str(pair.image1), pair.K0_matrix, pair.K1_matrix, ctx)

    def profile_arrays(
        self,
        image0: np.ndarray,
        image1: np.ndarray,
        K0: Any,
        K1: Any,
        ctx: ToolContext | None = None,
    ) -> PairProfile:
        """Profile two in-memory images (any dtype / channel count ``to_rgb8`` accepts)."""
        K0, K1 = np.asarray(K0, dtype=np.float64), np.asarray(K1, dtype=np.float64)
        return self._run(lambda: pair_from_arrays(image0, image1, K0, K1, self.long_side), ctx)

    def _run(self, load: Callable[[], PairImages], ctx: ToolContext | None) -> PairProfile:
        self.setup()
        ctx = ctx or ToolContext()
        # A context reused across pairs must not leak the previous pair's matches.
        cache.clear_profile_entries(ctx.cache)
        start = time.perf_counter()
        timings: dict[str, float] = {}
        status: dict[str, ProfileStatus] = {}
        reasons: dict[str, str] = {}
        values: dict[str, float] = {}
        images: PairImages | None = None
        try:
            images = load()
        except (ImageLoadError, ValueError) as e:
            reasons["load"] = str(e)
        timings["load"] = time.perf_counter() - start
        if images is not None:
            ctx.cache[cache.IMAGES] = images
            for tool in self.tools:
                output = self._run_tool(tool, images, ctx, timings)
                status[tool.name] = output.status
                if output.status != "ok":
                    reasons[tool.name] = output.message
                values.update(output.features())
        timings["total"] = time.perf_counter() - start
        return PairProfile(
            features={name: values.get(name, NAN) for name in self.feature_names},
            tools_run=[tool.name for tool in self.tools] if images is not None else [],
            timings_s=timings,
            status=status,
            reasons=reasons,
            groups=self.groups,
        )

    @staticmethod
    def _run_tool(
        tool: ProfilerTool, images: PairImages, ctx: ToolContext, timings: dict[str, float]
    ) -> ProfileOutput:
        start = time.perf_counter()
        try:
            output = tool.profile(images, ctx)
        except Exception as e:  # one broken tool must cost its features, not the profile
            output = tool.nan_output("failed", f"{type(e).__name__}: {e}")
        timings[tool.name] = time.perf_counter() - start
        return output


class ProfilePairTool(Tool[ProfileInput, PairProfile]):
    """The profiling agent as one typed tool, ``profile_pair``, for the PoseAgent loop.

    Its output is the :class:`PairProfile` (NaN features as JSON ``null``); the run context it
    is called with keeps the images, matches and descriptors for the later tools of the run.
    """

    input_model = ProfileInput
    output_model = PairProfile

    def __init__(self, agent: ProfilingAgent | None = None, name: str = "profile_pair") -> None:
        super().__init__(
            name,
            "Profile the image pair: image quality, ORB and XFeat match statistics, two-view "
            "geometry (H/F/E inlier ratios, rotation, parallax), optical flow, appearance "
            "change and scene cues, as one flat feature vector (null where not computable).",
        )
        self.agent = agent or ProfilingAgent()

    def run(self, args: ProfileInput, ctx: ToolContext) -> PairProfile:
        if args.long_side != self.agent.long_side:
            raise ValueError(
                f"this profiling agent works at {self.agent.long_side} px, got long_side="
                f"{args.long_side}"
            )
        return self.agent.profile(args.image0, args.image1, args.K0, args.K1, ctx)
