"""Relative-pose estimators: one module per method, one registry, one robust solver."""

from tools.estimators.base import (
    Availability,
    EstimateResult,
    Estimator,
    EstimatorConfig,
    Matches,
    SolveResult,
    SolverOptions,
    solve_relative_pose,
)
from tools.estimators.registry import (
    DEFAULT_ESTIMATORS,
    ENTRY_POINT_GROUP,
    EstimatorSpec,
    create_estimator,
    estimator_names,
    registered_estimators,
)
from tools.estimators.weights import (
    WeightSpec,
    WeightsUnavailableError,
    locate_weights,
    weights_report,
)

__all__ = [
    "DEFAULT_ESTIMATORS",
    "ENTRY_POINT_GROUP",
    "Availability",
    "EstimateResult",
    "Estimator",
    "EstimatorConfig",
    "EstimatorSpec",
    "Matches",
    "SolveResult",
    "SolverOptions",
    "WeightSpec",
    "WeightsUnavailableError",
    "create_estimator",
    "estimator_names",
    "locate_weights",
    "registered_estimators",
    "solve_relative_pose",
    "weights_report",
]
