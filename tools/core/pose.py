"""Rigid poses with named frames.

Convention (DESIGN.md): ``cam1_from_cam0 = [R | t]`` maps a point in camera-0 coordinates to
camera 1 as ``x1 = R @ x0 + t``. Every estimator converts to this at its boundary.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Matrix3 = Annotated[list[list[float]], Field(min_length=3, max_length=3)]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]

ROTATION_TOLERANCE = 1e-4


def _as_matrix(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} has non-finite entries")
    return array


def is_rotation(R: np.ndarray, tol: float = ROTATION_TOLERANCE) -> bool:
    """True when R is orthonormal with determinant +1 (within ``tol``)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1) < tol)


def project_to_rotation(M: np.ndarray) -> np.ndarray:
    """Closest rotation to M in the Frobenius sense (SVD), used to clean noisy inputs."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


class RelativePose(BaseModel):
    """A rigid transform ``cam1_from_cam0``: ``x1 = R @ x0 + t``.

    ``R`` is a 3×3 rotation, ``t`` a 3-vector (metric or up to scale, depending on the source).
    """

    model_config = ConfigDict(frozen=True)

    R: Matrix3
    t: Vector3

    @field_validator("R")
    @classmethod
    def _rotation_is_valid(cls, value: list[list[float]]) -> list[list[float]]:
        R = _as_matrix(value, (3, 3), "R")
        if not is_rotation(R, tol=1e-3):
            raise ValueError("R is not a rotation matrix (R^T R != I or det(R) != 1)")
        return value

    @field_validator("t")
    @classmethod
    def _translation_is_finite(cls, value: list[float]) -> list[float]:
        _as_matrix(value, (3,), "t")
        return value

    @classmethod
    def from_Rt(cls, R: np.ndarray, t: np.ndarray) -> RelativePose:
        return cls(R=np.asarray(R, float).tolist(), t=np.asarray(t, float).reshape(3).tolist())

    @classmethod
    def from_matrix(cls, T: np.ndarray | list[list[float]]) -> RelativePose:
        """From a 4×4 (or 3×4) ``cam1_from_cam0`` matrix."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape not in ((4, 4), (3, 4)):
            raise ValueError(f"pose matrix must be 4x4 or 3x4, got {T.shape}")
        if T.shape == (4, 4) and not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
            raise ValueError(f"last row of a rigid transform must be [0, 0, 0, 1], got {T[3]}")
        return cls.from_Rt(T[:3, :3], T[:3, 3])

    @classmethod
    def identity(cls) -> RelativePose:
        return cls.from_Rt(np.eye(3), np.zeros(3))

    @property
    def rotation(self) -> np.ndarray:
        return np.asarray(self.R, dtype=np.float64)

    @property
    def translation(self) -> np.ndarray:
        return np.asarray(self.t, dtype=np.float64)

    def matrix(self) -> np.ndarray:
        """4×4 homogeneous ``cam1_from_cam0``."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.translation
        return T

    def inverse(self) -> RelativePose:
        """``cam0_from_cam1``."""
        R = self.rotation
        return RelativePose.from_Rt(R.T, -R.T @ self.translation)


class Intrinsics(BaseModel):
    """A pinhole calibration matrix in pixels of the image file as given."""

    model_config = ConfigDict(frozen=True)

    K: Matrix3

    @model_validator(mode="after")
    def _check(self) -> Intrinsics:
        K = _as_matrix(self.K, (3, 3), "K")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise ValueError(
                f"K must be upper triangular with last row [0, 0, 1], got {K.tolist()}"
            )
        return self

    @property
    def matrix(self) -> np.ndarray:
        return np.asarray(self.K, dtype=np.float64)


def scale_intrinsics(K: np.ndarray, scale_x: float, scale_y: float) -> np.ndarray:
    """K for an image resized by (scale_x, scale_y), pixel-centre convention.

    Pixel centres sit at integer coordinates; resizing maps (u + 0.5) -> (u + 0.5) * s, so the
    principal point moves by (s - 1) / 2 beyond the plain scaling.
    """
    K = np.asarray(K, dtype=np.float64).copy()
    K[0, 0] *= scale_x
    K[0, 1] *= scale_x
    K[1, 1] *= scale_y
    K[0, 2] = (K[0, 2] + 0.5) * scale_x - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * scale_y - 0.5
    return K
