"""The unit of work: two images, their intrinsics and (optionally) the ground-truth pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from tools.core.pose import Intrinsics, Matrix3, RelativePose


class ImagePair(BaseModel):
    """Two views of a scene.

    ``image0``/``image1`` are file paths (absolute, or relative to the data set folder already
    resolved by the loader). ``K0``/``K1`` are 3×3 pinhole matrices in pixels of those files.
    ``cam1_from_cam0`` is the ground truth when known (``x1 = R x0 + t``).
    """

    model_config = ConfigDict(frozen=True)

    pair_id: str = Field(min_length=1)
    scene: str = "unknown"
    image0: Path
    image1: Path
    K0: Matrix3
    K1: Matrix3
    cam1_from_cam0: RelativePose | None = None
    source: str = ""

    @field_validator("K0", "K1")
    @classmethod
    def _valid_intrinsics(cls, value: list[list[float]]) -> list[list[float]]:
        Intrinsics(K=value)
        return value

    @property
    def K0_matrix(self) -> np.ndarray:
        return np.asarray(self.K0, dtype=np.float64)

    @property
    def K1_matrix(self) -> np.ndarray:
        return np.asarray(self.K1, dtype=np.float64)

    @property
    def has_ground_truth(self) -> bool:
        return self.cam1_from_cam0 is not None
