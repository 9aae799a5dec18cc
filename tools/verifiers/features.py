"""The geometric verifier's feature vector: one candidate pose against the pair's evidence.

Features, with stable names (NaN where not computable; XGBoost routes NaN explicitly):

- per profile matcher ``m`` in (orb, xfeat), from the candidate's essential matrix and the
  matcher's correspondences (all in normalised coordinates, errors in milliradians ≈
  pixels / focal × 1000, so they mean the same on every data set):
  ``m_n_matches``, ``m_sampson_q{10,25,50,75,90}`` (quantiles over all matches),
  ``m_frac@{t}`` (fraction of all matches within ``t`` mrad), ``m_profile_inliers``,
  ``m_prof_sampson_q50`` / ``m_prof_frac@{t}`` (the same on the matcher's own RANSAC
  inliers, which the candidate did not choose), ``m_cheirality`` and ``m_cheirality_best``
  (fraction of candidate-consistent matches in front of both cameras, with t and with the
  better of ±t: this separates the twisted pair, which has identical epipolar errors),
  ``m_derot_q50`` (median angle left between ``R f0`` and ``f1``, rotation-only evidence),
  ``m_t_given_R_deg`` (angle between the candidate's t and the t the profile inliers imply for
  the candidate's R), ``m_rot_agree_deg`` (angle to the rotation the profile recovered) and
  ``m_t_agree_deg`` (angle to the t the inliers imply for the profile's rotation),
  ``m_refine_dR_deg`` / ``m_refine_dt_deg`` (how far the pose moves when refined on the
  matcher's inliers: the most direct error estimate) and ``m_refined_frac@2`` (how well the
  refined pose explains all matches); ``refined_matchers_d{R,t}_deg``: agreement of the two
  matchers' refined poses;
- agreement with the pair's other candidates (:data:`PEER_FEATURES`);
- the estimator's own signals: ``est_log_matches``, ``est_log_inliers``, ``est_inlier_ratio``,
  ``est_match_score``, and a one-hot ``est_is_<name>`` of its identity;
- the pose itself: ``pose_rotation_deg``, ``pose_forward`` (|t_z| of the unit t);
- selected profile features (:data:`PROFILE_FEATURES`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tools.estimators.registry import DEFAULT_ESTIMATORS
from tools.verifiers.epipolar import (
    cheirality_fraction,
    derotation_residual_deg,
    direction_angle_folded_deg,
    normalised_points,
    refine_pose,
    rotation_angle_between_deg,
    sampson_angles,
    translation_given_rotation,
    unit_bearings,
)
from tools.verifiers.evidence import MATCHERS, MatchSet, PairEvidence

NAN = float("nan")

SAMPSON_QUANTILES: tuple[int, ...] = (10, 25, 50, 75, 90)
FRACTION_THRESHOLDS_MRAD: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
"""Inlier thresholds, milliradians. At a 640-px profile with f ≈ 500 px, 1 mrad ≈ 0.5 px."""
PROFILE_FRACTION_THRESHOLDS_MRAD: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)
CHEIRALITY_THRESHOLD_MRAD = 4.0
"""Matches within this Sampson distance of the candidate are triangulated for cheirality."""
MIN_MATCHES_FOR_STATS = 8

PROFILE_FEATURES: tuple[str, ...] = (
    "orb_matches",
    "orb_e_inlier_ratio",
    "orb_h_inlier_ratio",
    "orb_hf_ratio",
    "orb_parallax_deg",
    "orb_rotation_deg",
    "orb_overlap_min",
    "xfeat_matches",
    "xfeat_conf_mean",
    "xfeat_e_inlier_ratio",
    "xfeat_h_inlier_ratio",
    "xfeat_hf_ratio",
    "xfeat_planarity",
    "xfeat_parallax_deg",
    "xfeat_rotation_deg",
    "xfeat_forward_motion",
    "xfeat_disparity",
    "xfeat_scale_change",
    "xfeat_overlap_min",
)
"""Profile features the verifier reads (all produced by ``profile_orb`` / ``profile_xfeat``,
so they exist whenever the evidence does)."""

ESTIMATOR_IDENTITIES: tuple[str, ...] = DEFAULT_ESTIMATORS
"""Estimators with a one-hot column; any other (a plugin, a synthetic candidate) has all zeros."""


@dataclass(frozen=True)
class CandidateSignals:
    """The estimator's own confidence signals (as in the candidate table); None = unknown."""

    estimator: str = ""
    num_matches: int | None = None
    num_inliers: int | None = None
    inlier_ratio: float | None = None
    mean_match_score: float | None = None


def _matcher_feature_names(m: str) -> list[str]:
    names = [f"{m}_n_matches"]
    names += [f"{m}_sampson_q{q}" for q in SAMPSON_QUANTILES]
    names += [f"{m}_frac@{t:g}" for t in FRACTION_THRESHOLDS_MRAD]
    names += [f"{m}_profile_inliers", f"{m}_prof_sampson_q50"]
    names += [f"{m}_prof_frac@{t:g}" for t in PROFILE_FRACTION_THRESHOLDS_MRAD]
    names += [
        f"{m}_cheirality",
        f"{m}_cheirality_best",
        f"{m}_derot_q50",
        f"{m}_t_given_R_deg",
        f"{m}_rot_agree_deg",
        f"{m}_t_agree_deg",
        f"{m}_refine_dR_deg",
        f"{m}_refine_dt_deg",
        f"{m}_refined_frac@2",
    ]
    return names


PEER_FEATURES: tuple[str, ...] = (
    "peers_n",
    "peers_median_dR_deg",
    "peers_median_dt_deg",
    "peers_median_dmax_deg",
    "peers_min_dmax_deg",
)
"""Agreement with the pair's other candidates (those verified before this one in a run; all
others for Verifier-only selection): estimators fail in different ways, so a pose many others
agree with is more likely right. NaN without peers."""

Pose = tuple[np.ndarray, np.ndarray]
"""(R (3, 3), t (3,)) of a ``cam1_from_cam0``."""

FEATURE_NAMES: tuple[str, ...] = (
    *[name for m in MATCHERS for name in _matcher_feature_names(m)],
    "refined_matchers_dR_deg",
    "refined_matchers_dt_deg",
    *PEER_FEATURES,
    "est_log_matches",
    "est_log_inliers",
    "est_inlier_ratio",
    "est_match_score",
    *[f"est_is_{name}" for name in ESTIMATOR_IDENTITIES],
    "pose_rotation_deg",
    "pose_forward",
    *PROFILE_FEATURES,
)
"""Column order of :func:`candidate_features` (and of the shipped model)."""

PEER_COLUMNS: tuple[int, ...] = tuple(FEATURE_NAMES.index(name) for name in PEER_FEATURES)
"""Where :data:`PEER_FEATURES` sit in a feature vector (see :func:`with_peers`)."""


@dataclass(frozen=True)
class PreparedMatches:
    """A :class:`MatchSet` in normalised coordinates, computed once per pair and reused by
    every candidate: ``x0``/``x1`` (N, 2) normalised, ``f0``/``f1`` (N, 3) unit bearings,
    ``inliers`` the profile's mask."""

    x0: np.ndarray
    x1: np.ndarray
    f0: np.ndarray
    f1: np.ndarray
    inliers: np.ndarray

    @classmethod
    def from_matches(cls, matches: MatchSet, K0: np.ndarray, K1: np.ndarray) -> PreparedMatches:
        x0 = normalised_points(matches.points0, K0)
        x1 = normalised_points(matches.points1, K1)
        return cls(x0, x1, unit_bearings(x0), unit_bearings(x1), matches.inliers.astype(bool))

    def __len__(self) -> int:
        return len(self.x0)


@dataclass(frozen=True)
class PreparedEvidence:
    """:class:`PairEvidence` ready for many candidates (normalised once per pair)."""

    matches: dict[str, PreparedMatches]
    rotations: dict[str, np.ndarray]
    features: dict[str, float]

    @classmethod
    def from_evidence(
        cls,
        evidence: PairEvidence,
        K0: np.ndarray | Sequence[Sequence[float]],
        K1: np.ndarray | Sequence[Sequence[float]],
    ) -> PreparedEvidence:
        K0, K1 = np.asarray(K0, dtype=np.float64), np.asarray(K1, dtype=np.float64)
        matches = {
            m: PreparedMatches.from_matches(evidence.matches.get(m, MatchSet.empty()), K0, K1)
            for m in MATCHERS
        }
        return cls(matches, dict(evidence.rotations), dict(evidence.features))


def _matcher_features(
    m: str, prepared: PreparedMatches, R: np.ndarray, t: np.ndarray, R_profile: np.ndarray | None
) -> tuple[dict[str, float], tuple[np.ndarray, np.ndarray] | None]:
    """The matcher's features of the candidate, and the pose its matches refine it to."""
    values = dict.fromkeys(_matcher_feature_names(m), NAN)
    n = len(prepared)
    values[f"{m}_n_matches"] = math.log1p(n)
    values[f"{m}_profile_inliers"] = math.log1p(int(prepared.inliers.sum()))
    if R_profile is not None:
        values[f"{m}_rot_agree_deg"] = rotation_angle_between_deg(R, R_profile)
    if n < MIN_MATCHES_FOR_STATS:
        return values, None
    errors_mrad = sampson_angles(R, t, prepared.x0, prepared.x1) * 1000.0
    finite = np.where(np.isfinite(errors_mrad), errors_mrad, 1e6)
    for q, value in zip(SAMPSON_QUANTILES, np.percentile(finite, SAMPSON_QUANTILES), strict=True):
        # log keeps the quantiles comparable from 0.01 mrad (exact) to radians (wrong pose).
        values[f"{m}_sampson_q{q}"] = math.log10(float(value) + 1e-3)
    for threshold in FRACTION_THRESHOLDS_MRAD:
        values[f"{m}_frac@{threshold:g}"] = float(np.mean(finite < threshold))

    inliers = prepared.inliers
    f0_in, f1_in = prepared.f0[inliers], prepared.f1[inliers]
    if inliers.sum() >= MIN_MATCHES_FOR_STATS:
        profile_errors = finite[inliers]
        values[f"{m}_prof_sampson_q50"] = math.log10(float(np.median(profile_errors)) + 1e-3)
        for threshold in PROFILE_FRACTION_THRESHOLDS_MRAD:
            values[f"{m}_prof_frac@{threshold:g}"] = float(np.mean(profile_errors < threshold))
        values[f"{m}_derot_q50"] = float(np.median(derotation_residual_deg(R, f0_in, f1_in)))
        t_implied = translation_given_rotation(R, f0_in, f1_in)
        if t_implied is not None:
            values[f"{m}_t_given_R_deg"] = direction_angle_folded_deg(t, t_implied)
        if R_profile is not None:
            t_profile = translation_given_rotation(R_profile, f0_in, f1_in)
            if t_profile is not None:
                values[f"{m}_t_agree_deg"] = direction_angle_folded_deg(t, t_profile)

    consistent = finite < CHEIRALITY_THRESHOLD_MRAD
    if consistent.sum() >= MIN_MATCHES_FOR_STATS:
        f0_c, f1_c = prepared.f0[consistent], prepared.f1[consistent]
        with_t = cheirality_fraction(R, t, f0_c, f1_c)
        flipped = cheirality_fraction(R, -t, f0_c, f1_c)
        values[f"{m}_cheirality"] = with_t
        values[f"{m}_cheirality_best"] = float(np.nanmax([with_t, flipped]))

    # Refine on the matcher's own inliers (independent of the candidate), or on every match
    # when its RANSAC found too few; how far the pose moves estimates the candidate's error.
    use = inliers if inliers.sum() >= MIN_MATCHES_FOR_STATS else np.ones(n, dtype=bool)
    refined = refine_pose(R, t, prepared.x0[use], prepared.x1[use])
    if refined is not None:
        R_ref, t_ref = refined
        values[f"{m}_refine_dR_deg"] = rotation_angle_between_deg(R, R_ref)
        values[f"{m}_refine_dt_deg"] = direction_angle_folded_deg(t, t_ref)
        refined_errors = sampson_angles(R_ref, t_ref, prepared.x0, prepared.x1) * 1000.0
        values[f"{m}_refined_frac@2"] = float(np.mean(refined_errors < 2.0))
    return values, refined


def _signal_features(signals: CandidateSignals) -> dict[str, float]:
    def log_or_nan(value: int | None) -> float:
        return NAN if value is None else math.log1p(max(0, value))

    def float_or_nan(value: float | None) -> float:
        return NAN if value is None or not math.isfinite(value) else float(value)

    values = {
        "est_log_matches": log_or_nan(signals.num_matches),
        "est_log_inliers": log_or_nan(signals.num_inliers),
        "est_inlier_ratio": float_or_nan(signals.inlier_ratio),
        "est_match_score": float_or_nan(signals.mean_match_score),
    }
    for name in ESTIMATOR_IDENTITIES:
        values[f"est_is_{name}"] = 1.0 if signals.estimator == name else 0.0
    return values


def peer_features(R: np.ndarray, t: np.ndarray, peers: Sequence[Pose]) -> dict[str, float]:
    """:data:`PEER_FEATURES` of ``[R | t]`` against the other candidates ``peers``."""
    values = dict.fromkeys(PEER_FEATURES, NAN)
    values["peers_n"] = float(len(peers))
    if not peers:
        return values
    dR = np.array([rotation_angle_between_deg(R, peer_R) for peer_R, _ in peers])
    dt = np.array([direction_angle_folded_deg(t, peer_t) for _, peer_t in peers])
    dmax = np.fmax(dR, dt)
    values.update(
        peers_median_dR_deg=float(np.median(dR)),
        peers_median_dt_deg=float(np.nanmedian(dt)) if np.isfinite(dt).any() else NAN,
        peers_median_dmax_deg=float(np.median(dmax)),
        peers_min_dmax_deg=float(np.min(dmax)),
    )
    return values


def _unit_direction(t: np.ndarray) -> tuple[np.ndarray, float]:
    """(t as a unit (3,) vector, |t|); a zero t is returned as is (no direction to take)."""
    t = np.asarray(t, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(t))
    return (t / norm if norm > 1e-12 else t), norm


def with_peers(
    features: np.ndarray, R: np.ndarray, t: np.ndarray, peers: Sequence[Pose]
) -> np.ndarray:
    """A copy of a candidate's ``features`` with the peer columns recomputed for ``peers``.

    Only the peer features depend on the other candidates, and they are cheap; replaying a
    route step by step (each candidate seeing the candidates executed before it) needs the
    expensive evidence features once per candidate, not once per step.
    """
    values = peer_features(np.asarray(R, dtype=np.float64), _unit_direction(t)[0], peers)
    out = np.array(features, dtype=np.float64, copy=True)
    out[list(PEER_COLUMNS)] = [values[name] for name in PEER_FEATURES]
    return out


def candidate_features(
    evidence: PreparedEvidence,
    R: np.ndarray,
    t: np.ndarray,
    signals: CandidateSignals,
    peers: Sequence[Pose] = (),
) -> np.ndarray:
    """(F,) float64 features of the candidate ``cam1_from_cam0 = [R | t]`` in
    :data:`FEATURE_NAMES` order.

    Args:
        evidence: the pair's prepared profile evidence.
        R: 3×3 candidate rotation.
        t: (3,) candidate translation (any scale; only its direction is used).
        signals: the estimator's own confidence signals.
        peers: the pair's other candidates' poses (see :data:`PEER_FEATURES`).
    """
    R = np.asarray(R, dtype=np.float64)
    t_unit, norm = _unit_direction(t)
    values: dict[str, float] = {}
    refined = []
    for m in MATCHERS:
        matcher_values, matcher_refined = _matcher_features(
            m, evidence.matches[m], R, t_unit, evidence.rotations.get(m)
        )
        values.update(matcher_values)
        refined.append(matcher_refined)
    # Two independent matchers refining to the same pose is consensus evidence.
    both = [r for r in refined if r is not None]
    values["refined_matchers_dR_deg"] = (
        rotation_angle_between_deg(both[0][0], both[1][0]) if len(both) == 2 else NAN
    )
    values["refined_matchers_dt_deg"] = (
        direction_angle_folded_deg(both[0][1], both[1][1]) if len(both) == 2 else NAN
    )
    values.update(peer_features(R, t_unit, peers))
    values.update(_signal_features(signals))
    values["pose_rotation_deg"] = rotation_angle_between_deg(R, np.eye(3))
    values["pose_forward"] = abs(float(t_unit[2])) if norm > 1e-12 else NAN
    for name in PROFILE_FEATURES:
        value = evidence.features.get(name, NAN)
        values[name] = float(value) if value is not None else NAN
    return np.array([values[name] for name in FEATURE_NAMES], dtype=np.float64)
