"""Spatial spread of points over a coarse image grid (corner spread, visual overlap)."""

from __future__ import annotations

import numpy as np


def grid_counts(points: np.ndarray, size: tuple[int, int], cells: int = 8) -> np.ndarray:
    """(cells², ) point counts of a ``cells`` × ``cells`` grid over an image of ``size`` (w, h).

    ``points``: (N, 2) pixels; points on or past the border fall in the nearest cell.
    """
    width, height = size
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    columns = np.clip((points[:, 0] / width * cells).astype(int), 0, cells - 1)
    rows = np.clip((points[:, 1] / height * cells).astype(int), 0, cells - 1)
    return np.bincount(rows * cells + columns, minlength=cells**2)


def grid_occupancy(points: np.ndarray, size: tuple[int, int], cells: int = 8) -> float:
    """Fraction of grid cells holding at least one point (0 without points)."""
    if len(points) == 0:
        return 0.0
    return float(np.count_nonzero(grid_counts(points, size, cells)) / cells**2)


def grid_uniformity(points: np.ndarray, size: tuple[int, int], cells: int = 8) -> float:
    """Entropy of the grid counts divided by its maximum ``ln(cells²)``.

    1 for an even spread, 0 for no point or all points in one cell: a detector that finds its
    corners in one textured corner of the image constrains the pose poorly.
    """
    if len(points) == 0:
        return 0.0
    counts = grid_counts(points, size, cells).astype(np.float64)
    probabilities = counts[counts > 0] / counts.sum()
    return float(-(probabilities * np.log(probabilities)).sum() / np.log(cells**2))
