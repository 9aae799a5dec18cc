"""Synthetic two-view scenes with exact geometry for the verifier tests.

A random rigid motion looks at a random 3D point cloud; matches are the noisy projections plus
a share of outliers, split into two "profile matchers" as the profiling agent would leave them.
Everything is in pixels of a 640×480 camera; ``R``/``t`` are the true ``cam1_from_cam0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from poseagent.verification.augment import perturb_rotation
from tools.verifiers.evidence import MatchSet, PairEvidence

K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
SIZE = (640, 480)


@dataclass(frozen=True)
class Scene:
    K0: np.ndarray
    K1: np.ndarray
    R: np.ndarray
    t: np.ndarray
    points0: np.ndarray
    points1: np.ndarray
    is_inlier: np.ndarray


def random_rotation(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    theta = np.radians(rng.uniform(0, max_deg))
    A = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(theta) * A + (1 - np.cos(theta)) * A @ A


def project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:]


def make_scene(seed: int, n: int = 400, outliers: float = 0.2, noise_px: float = 0.5) -> Scene:
    """A scene with ``n`` points (before visibility culling) and an outlier share."""
    rng = np.random.default_rng(seed)
    R = random_rotation(rng, 15.0)
    t = rng.normal(size=3)
    t /= np.linalg.norm(t)
    z = rng.uniform(3.0, 10.0, n)
    X0 = np.column_stack([rng.uniform(-0.6, 0.6, n) * z, rng.uniform(-0.45, 0.45, n) * z, z])
    X1 = X0 @ R.T + t
    p0, p1 = project(K, X0), project(K, X1)
    visible = (X1[:, 2] > 0.5) & np.all((p1 >= 0) & (p1 < SIZE), axis=1)
    p0, p1 = p0[visible], p1[visible] + rng.normal(0, noise_px, (visible.sum(), 2))
    is_inlier = rng.random(len(p0)) >= outliers
    p1[~is_inlier] = rng.uniform((0, 0), SIZE, ((~is_inlier).sum(), 2))
    return Scene(K, K, R, t, p0, p1, is_inlier)


def scene_evidence(scene: Scene, seed: int = 0) -> PairEvidence:
    """Two profile match sets (a 50% subset and all matches) with their RANSAC-like inlier masks
    (the true inliers), and a profile rotation 0.2° off the truth."""
    rng = np.random.default_rng(seed)
    subset = rng.random(len(scene.points0)) < 0.5
    scores = np.ones(len(scene.points0))

    def matches(mask: np.ndarray) -> MatchSet:
        return MatchSet(
            scene.points0[mask], scene.points1[mask], scores[mask], scene.is_inlier[mask]
        )

    everything = np.ones(len(scene.points0), dtype=bool)
    return PairEvidence(
        matches={"orb": matches(subset), "xfeat": matches(everything)},
        rotations={"xfeat": perturb_rotation(scene.R, 0.2, rng)},
        features={"xfeat_matches": float(len(scene.points0))},
    )
