"""Profiling tools (``profile_*``): the pair's feature profile the ranker reads.

One module per tool; the feature names live in :mod:`tools.profilers.schema` and the run-cache
keys in :mod:`tools.profilers.cache`.
"""

from tools.profilers.base import ProfileInput, ProfileOutput, ProfileResult, ProfilerTool
from tools.profilers.images import PROFILE_LONG_SIDE, PairImages, ProfileView
from tools.profilers.schema import (
    ABLATIONS,
    FEATURE_SCHEMA_VERSION,
    FEATURES,
    GROUPS,
    FeatureSpec,
    feature_names,
    schema_hash,
)

__all__ = [
    "ABLATIONS",
    "FEATURES",
    "FEATURE_SCHEMA_VERSION",
    "GROUPS",
    "PROFILE_LONG_SIDE",
    "FeatureSpec",
    "PairImages",
    "ProfileInput",
    "ProfileOutput",
    "ProfileResult",
    "ProfileView",
    "ProfilerTool",
    "feature_names",
    "schema_hash",
]
