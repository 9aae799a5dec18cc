"""The one list of profiling tools, in the order an agent runs them.

Order matters only through ``requires``: a tool reads the cache entries of the tools it requires
(the appearance tool pools XFeat descriptors, the summary reads everything), so those come first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from tools.profilers.appearance import AppearanceProfiler
from tools.profilers.base import ProfilerTool
from tools.profilers.flow import FlowProfiler
from tools.profilers.models import ModelsProfiler, SceneModel
from tools.profilers.orb import OrbProfiler
from tools.profilers.quality import QualityProfiler
from tools.profilers.scene import SceneProfiler
from tools.profilers.summary import SummaryProfiler
from tools.profilers.xfeat import XFeatProfiler

PROFILERS: dict[str, Callable[..., ProfilerTool]] = {
    "profile_quality": QualityProfiler,
    "profile_orb": OrbProfiler,
    "profile_xfeat": XFeatProfiler,
    "profile_flow": FlowProfiler,
    "profile_appearance": AppearanceProfiler,
    "profile_scene": SceneProfiler,
    "profile_models": ModelsProfiler,
    "profile_summary": SummaryProfiler,
}
"""Tool name → class (called with its optional config); also the default run order."""


def create_profiler(name: str, *args: Any, **kwargs: Any) -> ProfilerTool:
    """Build one profiler by name; an unknown name fails with the list of known ones."""
    try:
        factory = PROFILERS[name]
    except KeyError:
        raise ValueError(f"unknown profiler '{name}' (known: {', '.join(PROFILERS)})") from None
    return factory(*args, **kwargs)


def default_profilers(scene_models: Sequence[SceneModel] | None = None) -> list[ProfilerTool]:
    """Every profiler with default settings; ``scene_models`` fill the ``profile_models`` slot
    (None: discover installed plugins)."""
    return [
        ModelsProfiler(scene_models) if name == "profile_models" else create_profiler(name)
        for name in PROFILERS
    ]
