"""Epipolar geometry of a candidate pose against correspondences it did not produce.

Shared by the geometric verifier's features and by the synthetic test scenes. Every function
works in normalised camera coordinates (``K^-1 [u, v, 1]``), so errors are angles (radians, to
first order) and mean the same thing on every data set and resolution.

Frames: a pose is ``cam1_from_cam0 = [R | t]`` (``x1 = R x0 + t``); ``points0``/``points1`` are
(N, 2) pixels of image 0 / image 1 in the frame of ``K0``/``K1``.
"""

from __future__ import annotations

import numpy as np

from tools.profilers.two_view import sampson_errors


def skew(v: np.ndarray) -> np.ndarray:
    """(3,) vector → 3×3 matrix ``[v]_x`` with ``[v]_x w = v × w``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def essential_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``E = [t]_x R`` of ``cam1_from_cam0``, so that ``x1^T E x0 = 0`` for normalised points."""
    t = np.asarray(t, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(t))
    # E is defined up to scale; a unit t keeps its entries O(1) whatever the source's units.
    return skew(t / norm if norm > 0 else t) @ np.asarray(R, dtype=np.float64)


def normalised_points(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixels → (N, 2) normalised camera coordinates ``(K^-1 [u, v, 1])[:2] / z``."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    homogeneous = np.column_stack([points, np.ones(len(points))])
    rays = homogeneous @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T
    normalised: np.ndarray = rays[:, :2] / rays[:, 2:]
    return normalised


def unit_bearings(normalised: np.ndarray) -> np.ndarray:
    """(N, 2) normalised coordinates → (N, 3) unit rays."""
    rays = np.column_stack([normalised, np.ones(len(normalised))])
    bearings: np.ndarray = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    return bearings


def sampson_angles(R: np.ndarray, t: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """(N,) Sampson (first-order epipolar) distances of normalised matches under ``[R | t]``.

    In normalised coordinates this is an angle in radians to first order (pixels / focal).
    Matches the pose cannot explain at all (E = 0, i.e. t = 0) get ``inf``.

    Args:
        R: 3×3 rotation of ``cam1_from_cam0``.
        t: (3,) translation of ``cam1_from_cam0`` (any scale).
        x0: (N, 2) normalised coordinates in camera 0.
        x1: (N, 2) normalised coordinates in camera 1.
    """
    if len(x0) == 0:
        return np.zeros(0)
    if float(np.linalg.norm(t)) < 1e-12:
        return np.full(len(x0), np.inf)
    return sampson_errors(essential_matrix(R, t), x0, x1)


def triangulated_depths(
    R: np.ndarray, t: np.ndarray, f0: np.ndarray, f1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Depths along each ray of the midpoint triangulation under ``[R | t]``.

    Solves ``l0 R f0 - l1 f1 = -t`` in the least-squares sense per match, so ``l0 f0`` is the
    point in camera 0 and ``l1 f1`` in camera 1 (up to the midpoint correction). Near-parallel
    rays (no parallax) give NaN.

    Args:
        R, t: ``cam1_from_cam0``.
        f0: (N, 3) unit bearings in camera 0.
        f1: (N, 3) unit bearings in camera 1.

    Returns:
        (l0, l1): (N,) depths along the rays of camera 0 and camera 1 (units of t).
    """
    a = f0 @ np.asarray(R, dtype=np.float64).T
    b = f1
    t = np.asarray(t, dtype=np.float64).reshape(3)
    ab = np.sum(a * b, axis=1)
    # Normal equations of [a, -b] [l0, l1]^T = -t with |a| = |b| = 1.
    det = 1.0 - ab**2
    at, bt = a @ t, b @ t
    with np.errstate(divide="ignore", invalid="ignore"):
        l0 = (-at + ab * bt) / det
        l1 = (bt - ab * at) / det
    parallel = det < 1e-10
    l0[parallel] = np.nan
    l1[parallel] = np.nan
    return l0, l1


def cheirality_fraction(R: np.ndarray, t: np.ndarray, f0: np.ndarray, f1: np.ndarray) -> float:
    """Fraction of matches triangulated in front of both cameras (NaN without usable rays).

    The essential matrix cannot tell ``(R, t)`` from ``(R, -t)`` or from the twisted pair
    (``R`` turned 180° about the baseline); cheirality can, so it separates a correct rotation
    from its twisted twin, which has identical epipolar errors.
    """
    if len(f0) == 0:
        return float("nan")
    l0, l1 = triangulated_depths(R, t, f0, f1)
    valid = np.isfinite(l0) & np.isfinite(l1)
    if not valid.any():
        return float("nan")
    return float(np.mean((l0[valid] > 0) & (l1[valid] > 0)))


def translation_given_rotation(R: np.ndarray, f0: np.ndarray, f1: np.ndarray) -> np.ndarray | None:
    """The unit t that best satisfies ``f1 · (t × R f0) = 0`` for a fixed R (linear, SVD).

    With the rotation fixed, every match constrains t to a plane: ``((R f0) × f1) · t = 0``.
    The least-squares direction says where the matches put the epipole if R is right; its sign
    is arbitrary. None with fewer than 3 matches.
    """
    if len(f0) < 3:
        return None
    A = np.cross(f0 @ np.asarray(R, dtype=np.float64).T, f1)
    norms = np.linalg.norm(A, axis=1, keepdims=True)
    # Rows of near-parallel rays carry no direction; weight the rest equally.
    keep = norms[:, 0] > 1e-9
    if keep.sum() < 3:
        return None
    A = A[keep] / norms[keep]
    _, _, Vt = np.linalg.svd(A, full_matrices=False)
    t: np.ndarray = Vt[-1]
    return t


def rotation_angle_between_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Geodesic angle between two rotations, degrees."""
    cos = (np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def direction_angle_folded_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions folded to [0, 90] (sign-free), NaN for a zero vector."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-12 or nb < 1e-12:
        return float("nan")
    cos = abs(float(np.dot(a, b))) / (na * nb)
    return float(np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))))


def derotation_residual_deg(R: np.ndarray, f0: np.ndarray, f1: np.ndarray) -> np.ndarray:
    """(N,) angles between ``R f0`` and ``f1``: what ``R`` leaves for translation to explain."""
    cos = np.sum((f0 @ np.asarray(R, dtype=np.float64).T) * f1, axis=1)
    angles: np.ndarray = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return angles


REFINE_LOSS_SCALE = 2e-3
"""Cauchy loss scale of :func:`refine_pose`, normalised units (≈ 1 px at a 640-px profile)."""
_UNIT_CAMERA = {"model": "PINHOLE", "width": 2, "height": 2, "params": [1.0, 1.0, 0.0, 0.0]}


def refine_pose(
    R: np.ndarray, t: np.ndarray, x0: np.ndarray, x1: np.ndarray, max_iterations: int = 30
) -> tuple[np.ndarray, np.ndarray] | None:
    """Locally refine ``[R | t]`` on normalised matches (poselib, robust Cauchy loss).

    Started from the candidate, the optimiser walks to the nearest pose these matches support;
    how far it walks estimates how wrong the candidate is (when the matches are good), which
    is the verifier's most direct evidence. None with fewer than 8 matches.

    Args:
        R, t: ``cam1_from_cam0`` to start from (t any scale).
        x0, x1: (N, 2) normalised coordinates in camera 0 / camera 1.

    Returns:
        (R_refined, t_refined unit) or None.
    """
    import poselib

    if len(x0) < 8 or float(np.linalg.norm(t)) < 1e-12:
        return None
    pose = poselib.CameraPose()
    pose.R = np.asarray(R, dtype=np.float64)
    pose.t = np.asarray(t, dtype=np.float64) / float(np.linalg.norm(t))
    refined, _ = poselib.refine_relative_pose(
        np.ascontiguousarray(x0),
        np.ascontiguousarray(x1),
        pose,
        _UNIT_CAMERA,
        _UNIT_CAMERA,
        {"loss_type": "CAUCHY", "loss_scale": REFINE_LOSS_SCALE, "max_iterations": max_iterations},
    )
    R_out = np.asarray(refined.R, dtype=np.float64)
    t_out = np.asarray(refined.t, dtype=np.float64)
    norm = float(np.linalg.norm(t_out))
    if not (np.all(np.isfinite(R_out)) and np.isfinite(norm) and norm > 1e-12):
        return None
    return R_out, t_out / norm
