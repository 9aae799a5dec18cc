"""What an estimator returns: a typed pose candidate or a failure status."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tools.core.pose import RelativePose

EstimateStatus = Literal["ok", "degenerate", "failed", "timeout", "unavailable"]
"""``ok``: a pose; ``degenerate``: too little evidence for a pose (few matches, no inliers);
``failed``: the estimator ran and could not produce a pose (bad input, solver failure);
``timeout``: stopped at its time limit; ``unavailable``: its weights or dependencies are absent."""


class PoseCandidate(BaseModel):
    """One estimator's answer for one pair.

    ``cam1_from_cam0`` is set exactly when ``status == "ok"``. ``runtime_s`` maps stage names
    (``load``, ``extract``, ``match``, ``solve``) to seconds; ``total_s`` is wall time for the call.
    """

    model_config = ConfigDict(frozen=True)

    estimator: str
    status: EstimateStatus
    cam1_from_cam0: RelativePose | None = None
    num_keypoints0: int = 0
    num_keypoints1: int = 0
    num_matches: int = 0
    num_inliers: int = 0
    inlier_ratio: float = 0.0
    mean_match_score: float | None = None
    runtime_s: dict[str, float] = Field(default_factory=dict)
    total_s: float = 0.0
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "ok" and self.cam1_from_cam0 is not None


class Correspondences(BaseModel):
    """Matched pixel coordinates in the original images, with an inlier mask when solved.

    ``points0``/``points1``: (N, 2) pixels of image 0 / image 1; ``scores``: (N,) matcher confidence
    (1.0 where the matcher gives none); ``inliers``: (N,) boolean mask from the robust solver.
    Kept out of trace bodies: estimators stash them in the run context and return them only when
    the caller asks.
    """

    model_config = ConfigDict(frozen=True)

    points0: list[list[float]]
    points1: list[list[float]]
    scores: list[float]
    inliers: list[bool]

    @classmethod
    def from_arrays(
        cls,
        points0: np.ndarray,
        points1: np.ndarray,
        scores: np.ndarray | None = None,
        inliers: np.ndarray | None = None,
    ) -> Correspondences:
        n = len(points0)
        return cls(
            points0=np.asarray(points0, float).reshape(n, 2).tolist(),
            points1=np.asarray(points1, float).reshape(n, 2).tolist(),
            scores=(np.ones(n) if scores is None else np.asarray(scores, float)).tolist(),
            inliers=(np.zeros(n, bool) if inliers is None else np.asarray(inliers, bool)).tolist(),
        )

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = len(self.points0)
        return (
            np.asarray(self.points0, dtype=np.float64).reshape(n, 2),
            np.asarray(self.points1, dtype=np.float64).reshape(n, 2),
            np.asarray(self.scores, dtype=np.float64),
            np.asarray(self.inliers, dtype=bool),
        )
