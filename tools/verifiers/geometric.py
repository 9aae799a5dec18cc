"""``verify_geometric``: the CPU-first verifier, XGBoost on geometric evidence.

Two gradient-boosted regressors predict ``log(1 + e_R)`` and ``log(1 + e_t)`` (degrees) from
:func:`tools.verifiers.features.candidate_features`: how the profile's independent ORB and XFeat
matches agree with the candidate's epipolar geometry, the estimator's own signals, its identity,
profile features and agreement with the profile's rotations. Per candidate it costs a few
Sampson evaluations and two tree ensembles (about a millisecond); the pair-level work (the
profile matches) is shared with the profiling agent through the run context.

A model is three files next to each other (``poseagent/models/verifier_geometric.*`` ships
one, trained by ``poseagent verify train``)::

    verifier_geometric.json        metadata: format, feature names, training summary
    verifier_geometric.rot.ubj     XGBoost booster for log(1 + e_R)
    verifier_geometric.trans.ubj   XGBoost booster for log(1 + e_t)
"""

from __future__ import annotations

import importlib.resources
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agentkit.tool import ToolContext
from tools.core.metrics import FAILURE_ERROR_DEG
from tools.core.pose import RelativePose
from tools.profilers.base import ProfilerTool
from tools.verifiers.base import VerifierTool, VerifyInput
from tools.verifiers.evidence import gather_evidence
from tools.verifiers.features import (
    FEATURE_NAMES,
    CandidateSignals,
    PreparedEvidence,
    candidate_features,
)

MODEL_FORMAT = "poseagent-verifier-geometric/1"
DEFAULT_MODEL_NAME = "verifier_geometric.json"
TRANSLATION_MAX_DEG = 90.0
"""The folded translation error never exceeds 90°, so predictions are clipped there."""
PREPARED_CACHE_KEY = "verify/geometric_evidence"
"""``ctx.cache`` entry: (pair source, :class:`PreparedEvidence`) reused by later candidates."""
PEERS_CACHE_KEY = "verify/geometric_peers"
"""``ctx.cache`` entry: (pair source, list of (R, t)) of the candidates verified so far on the
pair; each new candidate is compared with them (the peer features), then joins them."""


class ModelUnavailableError(RuntimeError):
    """A verifier model file is missing, unreadable or of another format. Names the file."""


def packaged_model_path(name: str = DEFAULT_MODEL_NAME) -> Path:
    """Where a shipped model file lives inside the installed ``poseagent`` package."""
    return Path(str(importlib.resources.files("poseagent").joinpath("models", name)))


def _booster_paths(path: Path) -> tuple[Path, Path]:
    stem = path.with_suffix("")
    return stem.with_name(stem.name + ".rot.ubj"), stem.with_name(stem.name + ".trans.ubj")


@dataclass
class GeometricModel:
    """The two boosters and the feature order they were trained on.

    ``rotation``/``translation``: ``xgboost.Booster`` on log(1 + degrees); ``feature_names``:
    column order; ``meta``: what trained it (data, config, summary), for provenance.
    """

    rotation: Any
    translation: Any
    feature_names: tuple[str, ...] = FEATURE_NAMES
    meta: dict[str, Any] = field(default_factory=dict)

    def predict(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, F) features → (e_R_hat (N,), e_t_hat (N,)) in degrees."""
        features = np.atleast_2d(np.asarray(features, dtype=np.float32))
        if features.shape[1] != len(self.feature_names):
            raise ValueError(
                f"expected {len(self.feature_names)} features per row, got {features.shape[1]}"
            )
        log_R = np.asarray(self.rotation.inplace_predict(features, missing=np.nan))
        log_t = np.asarray(self.translation.inplace_predict(features, missing=np.nan))
        e_R = np.clip(np.expm1(log_R.astype(np.float64)), 0.0, FAILURE_ERROR_DEG)
        e_t = np.clip(np.expm1(log_t.astype(np.float64)), 0.0, TRANSLATION_MAX_DEG)
        return e_R, e_t

    def save(self, path: str | Path) -> None:
        """Write the metadata JSON at ``path`` and the boosters beside it."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rot_path, trans_path = _booster_paths(path)
        self.rotation.save_model(str(rot_path))
        self.translation.save_model(str(trans_path))
        payload = {
            "format": MODEL_FORMAT,
            "feature_names": list(self.feature_names),
            "meta": self.meta,
        }
        path.write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n")

    @classmethod
    def load(cls, path: str | Path | None = None, nthread: int = 1) -> GeometricModel:
        """Read a model (default: the packaged one).

        Raises:
            ModelUnavailableError: a file is missing or of another format, or its feature
                names differ from this code's (a model trained on another feature set would
                silently read the wrong columns).
        """
        import xgboost as xgb

        path = packaged_model_path() if path is None else Path(path)
        rot_path, trans_path = _booster_paths(path)
        for required in (path, rot_path, trans_path):
            if not required.is_file():
                raise ModelUnavailableError(
                    f"geometric verifier model file not found: {required} (train one with "
                    "'poseagent verify train')"
                )
        try:
            payload = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ModelUnavailableError(f"cannot read {path}: {e}") from e
        if payload.get("format") != MODEL_FORMAT:
            raise ModelUnavailableError(
                f"{path} has format {payload.get('format')!r}, expected {MODEL_FORMAT!r}"
            )
        names = tuple(payload.get("feature_names", ()))
        if names != FEATURE_NAMES:
            missing = sorted(set(FEATURE_NAMES) - set(names))
            extra = sorted(set(names) - set(FEATURE_NAMES))
            raise ModelUnavailableError(
                f"{path} was trained on another feature set (missing {missing[:5]}, "
                f"unknown {extra[:5]}): retrain it with 'poseagent verify train'"
            )
        boosters = []
        for booster_path in (rot_path, trans_path):
            booster = xgb.Booster()
            try:
                booster.load_model(str(booster_path))
            except xgb.core.XGBoostError as e:
                raise ModelUnavailableError(f"cannot read {booster_path}: {e}") from e
            # One thread: a prediction is one row, and thread start-up would dominate it.
            booster.set_param({"nthread": nthread})
            boosters.append(booster)
        return cls(boosters[0], boosters[1], names, dict(payload.get("meta", {})))


def default_profilers() -> list[ProfilerTool]:
    """The two profiling tools whose matches are the verifier's evidence."""
    from tools.profilers.orb import OrbProfiler
    from tools.profilers.xfeat import XFeatProfiler

    return [OrbProfiler(), XFeatProfiler()]


class GeometricVerifierTool(VerifierTool):
    """``verify_geometric``: predicted (e_R, e_t) from the profile's matches.

    ``model``: a loaded :class:`GeometricModel`, or None to load ``model_path`` (default: the
    packaged one) on first use; ``profilers``: the tools run when the profile's matches are not
    in the run context (default ``profile_orb`` and ``profile_xfeat``).
    """

    def __init__(
        self,
        model: GeometricModel | None = None,
        *,
        model_path: str | Path | None = None,
        profilers: Sequence[ProfilerTool] | None = None,
        name: str = "verify_geometric",
    ) -> None:
        super().__init__(
            name,
            "Predict the rotation error and translation-direction error (degrees) of a "
            "candidate cam1_from_cam0 without ground truth, from how the profile's "
            "independent ORB and XFeat matches fit the candidate's epipolar geometry "
            "(Sampson errors, inlier fractions, cheirality), the estimator's own signals and "
            "agreement with the profile's rotations. Cheap: about a millisecond per candidate.",
        )
        self._model = model
        self.model_path = model_path
        self._profilers = list(profilers) if profilers is not None else None

    @property
    def model(self) -> GeometricModel:
        if self._model is None:
            self._model = GeometricModel.load(self.model_path)
        return self._model

    @property
    def verifier_id(self) -> str:
        version = self.model.meta.get("version", "unversioned")
        return f"geometric/{version}"

    def setup(self) -> None:
        """Load the model and the profilers' networks (idempotent), outside any timing."""
        _ = self.model
        for tool in self.profilers:
            tool.setup()

    @property
    def profilers(self) -> list[ProfilerTool]:
        if self._profilers is None:
            self._profilers = default_profilers()
        return self._profilers

    def prepared_evidence(
        self, args: VerifyInput, ctx: ToolContext
    ) -> tuple[PreparedEvidence, float]:
        """The pair's evidence, prepared once per pair and kept in ``ctx.cache``; also the
        seconds spent producing it now (0 when it was cached)."""
        source = (args.image0, args.image1, json.dumps([args.K0, args.K1]))
        cached = ctx.cache.get(PREPARED_CACHE_KEY)
        if cached is not None and cached[0] == source:
            return cached[1], 0.0
        start = time.perf_counter()
        evidence = gather_evidence(args.image0, args.image1, args.K0, args.K1, ctx, self.profilers)
        prepared = PreparedEvidence.from_evidence(evidence, args.K0, args.K1)
        ctx.cache[PREPARED_CACHE_KEY] = (source, prepared)
        return prepared, time.perf_counter() - start

    @staticmethod
    def peers(args: VerifyInput, ctx: ToolContext) -> list[tuple[np.ndarray, np.ndarray]]:
        """The poses verified before on this pair (a fresh list for a new pair)."""
        source = (args.image0, args.image1, json.dumps([args.K0, args.K1]))
        cached = ctx.cache.get(PEERS_CACHE_KEY)
        if cached is None or cached[0] != source:
            cached = (source, [])
            ctx.cache[PEERS_CACHE_KEY] = cached
        peers: list[tuple[np.ndarray, np.ndarray]] = cached[1]
        return peers

    def note_verified(self, args: VerifyInput, ctx: ToolContext) -> None:
        """The candidate becomes a peer of the pair's later candidates, as if verified here
        (once: a candidate verified twice is not its own peer)."""
        pose = args.candidate.cam1_from_cam0
        if not args.candidate.ok or pose is None:
            return
        known = self.peers(args, ctx)
        if not any(_is_pose(R, t, pose) for R, t in known):
            known.append((pose.rotation, pose.translation))

    def predict(self, args: VerifyInput, ctx: ToolContext) -> tuple[float, float, float]:
        prepared, pair_time = self.prepared_evidence(args, ctx)
        candidate = args.candidate
        assert candidate.cam1_from_cam0 is not None  # run() only calls predict for ok ones
        pose = candidate.cam1_from_cam0
        # A candidate verified twice must not count as its own peer.
        others = [(R, t) for R, t in self.peers(args, ctx) if not _is_pose(R, t, pose)]
        signals = CandidateSignals(
            estimator=candidate.estimator,
            num_matches=candidate.num_matches,
            num_inliers=candidate.num_inliers,
            inlier_ratio=candidate.inlier_ratio,
            mean_match_score=candidate.mean_match_score,
        )
        features = candidate_features(prepared, pose.rotation, pose.translation, signals, others)
        self.note_verified(args, ctx)
        e_R, e_t = self.model.predict(features[None])
        return float(e_R[0]), float(e_t[0]), pair_time


def _is_pose(R: np.ndarray, t: np.ndarray, pose: RelativePose) -> bool:
    """Whether the peer ``(R, t)`` is exactly ``pose``."""
    return np.array_equal(R, pose.rotation) and np.array_equal(t, pose.translation)
