"""Training candidates beyond the table: perturbed real candidates and synthetic ones around the
ground truth, across the whole error range.

Estimators give a verifier few bad-but-plausible candidates per pair, and their errors cluster
where the estimators are good. Sampling poses around the ground truth with chosen errors gives
unlimited candidates with exact labels and covers 0–180° evenly on a log scale, so the verifier
sees what a 0.3° and a 30° error look like on the same pair. Perturbing real candidates keeps
their estimator identity and signals, which teaches the verifier that an estimator's confidence
does not guarantee its pose.

Frames: every pose is ``cam1_from_cam0 = [R | t]``; errors follow :mod:`tools.core.metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from tools.core.metrics import rotation_error_deg, translation_error_deg

CandidateKind = Literal["table", "perturbed", "synthetic"]

MIN_ERROR_DEG = 0.02
"""Smallest error sampled (log scale); below it, ground truth noise dominates anyway."""


@dataclass(frozen=True)
class AugmentConfig:
    """How many extra candidates a pair gets, and how they are drawn."""

    # Synthetic candidates around the ground truth per pair.
    synthetic_per_pair: int = 12
    # Perturbed copies of each working table candidate.
    perturbed_per_candidate: int = 1
    # Largest rotation / translation-direction perturbation of a table candidate, degrees.
    perturb_max_rotation_deg: float = 30.0
    perturb_max_translation_deg: float = 45.0
    # Probability that a synthetic candidate is the twisted pair of a near-correct pose: same
    # epipolar geometry, rotation off by ~180° about the baseline (only cheirality tells).
    twisted_probability: float = 0.05


def random_unit(rng: np.random.Generator) -> np.ndarray:
    """(3,) uniformly distributed unit vector."""
    v = rng.normal(size=3)
    unit: np.ndarray = v / np.linalg.norm(v)
    return unit


def axis_angle(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """3×3 rotation by ``angle_deg`` about the unit ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    theta = np.radians(angle_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R: np.ndarray = np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)
    return R


def perturb_rotation(R: np.ndarray, angle_deg: float, rng: np.random.Generator) -> np.ndarray:
    """``R`` turned by exactly ``angle_deg`` about a random axis (so the error is that angle)."""
    turned: np.ndarray = axis_angle(random_unit(rng), angle_deg) @ R
    return turned


def perturb_direction(t: np.ndarray, angle_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Unit ``t`` turned by exactly ``angle_deg`` about a random axis perpendicular to it."""
    t = np.asarray(t, dtype=np.float64)
    norm = float(np.linalg.norm(t))
    if norm < 1e-12:
        return random_unit(rng)
    t = t / norm
    axis = np.cross(t, random_unit(rng))
    while np.linalg.norm(axis) < 1e-6:
        axis = np.cross(t, random_unit(rng))
    turned: np.ndarray = axis_angle(axis, angle_deg) @ t
    return turned


def log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


@dataclass(frozen=True)
class SampledCandidate:
    """One training candidate: pose, how it was made, its exact errors (degrees)."""

    R: np.ndarray
    t: np.ndarray
    kind: CandidateKind
    e_R: float
    e_t: float


def labelled(
    R: np.ndarray, t: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, kind: CandidateKind
) -> SampledCandidate:
    """Attach the exact errors against the ground truth."""
    return SampledCandidate(R, t, kind, rotation_error_deg(R, R_gt), translation_error_deg(t, t_gt))


def synthetic_candidates(
    R_gt: np.ndarray,
    t_gt: np.ndarray,
    count: int,
    rng: np.random.Generator,
    config: AugmentConfig | None = None,
) -> list[SampledCandidate]:
    """``count`` candidates around the ground truth with log-uniform errors.

    Rotation errors span [0.02°, 180°], translation-direction errors [0.02°, 90°] (the folded
    metric's range), drawn independently so that either can be small while the other is large;
    a translation's sign is flipped at random (the metric ignores it, cheirality does not).
    """
    config = config or AugmentConfig()
    R_gt = np.asarray(R_gt, dtype=np.float64)
    t_gt = np.asarray(t_gt, dtype=np.float64).reshape(3)
    out = []
    for _ in range(count):
        e_R = log_uniform(rng, MIN_ERROR_DEG, 180.0)
        e_t = log_uniform(rng, MIN_ERROR_DEG, 90.0)
        R = perturb_rotation(R_gt, e_R, rng)
        t = perturb_direction(t_gt, e_t, rng)
        if rng.random() < 0.5:
            t = -t
        if rng.random() < config.twisted_probability and np.linalg.norm(t_gt) > 1e-12:
            # The twisted pair of a near-correct pose: a half-turn about the baseline.
            near = perturb_rotation(R_gt, log_uniform(rng, MIN_ERROR_DEG, 2.0), rng)
            baseline = near.T @ t  # the baseline direction in camera 0 for [near | t]
            R = near @ axis_angle(baseline, 180.0)
        out.append(labelled(R, t, R_gt, t_gt, "synthetic"))
    return out


def perturbed_candidates(
    R: np.ndarray,
    t: np.ndarray,
    R_gt: np.ndarray,
    t_gt: np.ndarray,
    count: int,
    rng: np.random.Generator,
    config: AugmentConfig | None = None,
) -> list[SampledCandidate]:
    """``count`` copies of a real candidate with its rotation and/or translation turned.

    Each copy turns the rotation (probability 0.7) and/or the translation direction (0.7,
    at least one of the two) by a log-uniform angle up to the configured maxima.
    """
    config = config or AugmentConfig()
    out = []
    for _ in range(count):
        turn_R = rng.random() < 0.7
        turn_t = rng.random() < 0.7 or not turn_R
        R_new = (
            perturb_rotation(R, log_uniform(rng, 0.05, config.perturb_max_rotation_deg), rng)
            if turn_R
            else np.asarray(R, dtype=np.float64)
        )
        t_new = (
            perturb_direction(t, log_uniform(rng, 0.1, config.perturb_max_translation_deg), rng)
            if turn_t
            else np.asarray(t, dtype=np.float64)
        )
        out.append(labelled(R_new, t_new, R_gt, t_gt, "perturbed"))
    return out


def synthetic_peers(
    R_gt: np.ndarray,
    t_gt: np.ndarray,
    count: int,
    rng: np.random.Generator,
    gross_probability: float = 0.15,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Poses standing in for other estimators' candidates on a pair without table rows:
    mostly good (log-uniform 0.1°–10° in R and t), with a share of gross failures (10°–180°)."""
    peers = []
    for _ in range(count):
        if rng.random() < gross_probability:
            e_R, e_t = log_uniform(rng, 10.0, 180.0), log_uniform(rng, 10.0, 90.0)
        else:
            e_R, e_t = log_uniform(rng, 0.1, 10.0), log_uniform(rng, 0.1, 10.0)
        peers.append((perturb_rotation(R_gt, e_R, rng), perturb_direction(t_gt, e_t, rng)))
    return peers


def pair_rng(pair_key: str, seed: int) -> np.random.Generator:
    """A generator that depends only on the pair and the seed, so a pair's augmented candidates
    are the same whichever pairs are loaded alongside it (repeatable folds and training)."""
    import hashlib

    digest = hashlib.sha256(f"{seed}:{pair_key}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))
