"""The learned ranking agent: an XGBoost ranker scores every candidate estimator from the profile.

One model input row per (pair, estimator): the pair's profile features (NaN where missing, which
XGBoost routes down its learned default branch) followed by a one-hot of the estimator identity.
The model's score for each candidate, sorted descending, is the execution route.

Robustness to a changed estimator set, explicitly:

- a candidate the model was not trained on has no one-hot column, so it cannot be scored
  honestly: it is **ranked last, unscored** (``unseen="last"``, the default: the agent may still
  reach it with enough budget) or **dropped** (``unseen="drop"``, recorded in
  :attr:`Route.dropped`); either way :attr:`Route.reason` names it;
- an estimator unavailable on this machine is simply not in ``RouteContext.candidates``.

A features dict with names the current feature schema does not know comes from another schema
version: that is an error (:class:`FeatureSchemaError`), never a silent re-mapping. A model file
trained on another schema version is refused at load time for the same reason.

Usage::

    ranker = LearnedRanker.from_pretrained()          # the model shipped in poseagent/models/
    route = ranker.plan(RouteContext(pair_id="p", features=profile.features,
                                     candidates=["sift", "xfeat", "aliked_lightglue"]))
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from importlib.resources import files
from pathlib import Path
from typing import Any, Literal

import numpy as np
import xgboost as xgb
from pydantic import BaseModel, ConfigDict, Field

from policies.route import Route, RouteContext
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, FEATURES_BY_NAME, schema_hash

MODEL_FILE = "ranker.json"
METADATA_FILE = "ranker.meta.json"
METADATA_FORMAT = "poseagent-ranker/1"
ONEHOT_PREFIX = "estimator__"
"""One-hot column names are ``estimator__<name>``: no clash with profile feature names."""

Unseen = Literal["last", "drop"]


def default_model_dir() -> Path:
    """Where the shipped model lives: ``poseagent/models/`` inside the installed package."""
    return Path(str(files("poseagent") / "models"))


class FeatureSchemaError(ValueError):
    """Profile features or a model that belong to another feature-schema version."""


class RankerMetadata(BaseModel):
    """Everything needed to use (and to reproduce) a trained ranker, stored beside the model.

    ``feature_names`` are the profile features the model reads, in input-column order, followed
    by one one-hot column per entry of ``estimators``. ``fixed_order`` is the win-rate order of the
    same training data, the fixed-order baseline's default.
    """

    model_config = ConfigDict(frozen=True)

    format: str = METADATA_FORMAT
    feature_schema_version: int
    feature_schema_hash: str
    feature_group: str
    feature_names: list[str]
    estimators: list[str]
    hyperparameters: dict[str, Any]
    seed: int
    xgboost_version: str
    label: str = "relevance = N - rank, rank = 1 + number of strictly smaller pose errors"
    fixed_order: list[str] = Field(default_factory=list)
    training: dict[str, Any] = Field(default_factory=dict)
    model_file: str = MODEL_FILE
    model_sha256: str = ""

    @property
    def onehot_columns(self) -> list[str]:
        return [ONEHOT_PREFIX + name for name in self.estimators]

    @property
    def input_columns(self) -> list[str]:
        return [*self.feature_names, *self.onehot_columns]


def check_schema(features: Mapping[str, Any]) -> None:
    """Raise :class:`FeatureSchemaError` if ``features`` names a feature this schema lacks."""
    unknown = sorted(name for name in features if name not in FEATURES_BY_NAME)
    if unknown:
        shown = ", ".join(unknown[:5]) + (
            f" (+{len(unknown) - 5} more)" if len(unknown) > 5 else ""
        )
        raise FeatureSchemaError(
            f"the profile has {len(unknown)} feature(s) unknown to feature schema "
            f"v{FEATURE_SCHEMA_VERSION}: {shown}; it was computed with another schema version: "
            "re-profile the pair with this version"
        )


def feature_vector(features: Mapping[str, float | None], names: Sequence[str]) -> np.ndarray:
    """(F,) float64 in ``names`` order; a missing name or a None value is NaN."""
    values = [features.get(name) for name in names]
    return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)


def design_matrix(
    profiles: np.ndarray, estimator_index: Sequence[int], n_estimators: int
) -> np.ndarray:
    """Model input rows for ``P`` pairs × the given estimators, pair-major (grouped by pair).

    ``profiles``: (P, F) features; ``estimator_index``: the model's one-hot index of each
    candidate (the same for every pair). Returns (P · len(estimator_index), F + n_estimators):
    row ``p · M + j`` is pair ``p``'s profile followed by the one-hot of candidate ``j``.
    XGBoost's ranking objectives need each query group's rows contiguous, which pair-major
    order guarantees.
    """
    profiles = np.atleast_2d(np.asarray(profiles, dtype=np.float64))
    index = np.asarray(estimator_index, dtype=np.int64)
    n_pairs, n_candidates = profiles.shape[0], index.size
    onehot = np.zeros((n_candidates, n_estimators), dtype=np.float64)
    onehot[np.arange(n_candidates), index] = 1.0
    left = np.repeat(profiles, n_candidates, axis=0)
    right = np.tile(onehot, (n_pairs, 1))
    return np.hstack([left, right])


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class LearnedRanker:
    """A :class:`~policies.route.RoutePlanner` backed by a trained XGBoost ranker.

    Build one with :meth:`from_pretrained` (a saved model) or
    :func:`poseagent.ranking.train.train_ranker` (from tables). ``unseen`` chooses what happens
    to candidates the model was not trained on: ``"last"`` (ranked after every scored one,
    unscored) or ``"drop"`` (left out of the route, with the reason in ``Route.dropped``).
    """

    name = "learned_ranker"

    def __init__(
        self,
        booster: xgb.Booster,
        metadata: RankerMetadata,
        *,
        unseen: Unseen = "last",
        source: str | None = None,
    ) -> None:
        if unseen not in ("last", "drop"):
            raise ValueError(f"unseen must be 'last' or 'drop', got {unseen!r}")
        _check_metadata(metadata)
        self.booster = booster
        # Inference batches are one pair's N rows: one thread beats a pool's start-up cost.
        self.booster.set_param({"nthread": 1})
        self.metadata = metadata
        self.unseen: Unseen = unseen
        self.source = source
        self._index = {name: i for i, name in enumerate(metadata.estimators)}

    # ---- persistence -----------------------------------------------------------------------

    @classmethod
    def from_pretrained(
        cls, path: str | Path | None = None, *, unseen: Unseen = "last"
    ) -> LearnedRanker:
        """Load a saved ranker: a folder holding ``ranker.json`` + ``ranker.meta.json``, or the
        model file itself (its metadata beside it). Default: the model shipped in the package."""
        model_path, meta_path = resolve_model_paths(path)
        if not model_path.is_file() or not meta_path.is_file():
            raise FileNotFoundError(
                f"no trained ranker at {model_path.parent} (need {model_path.name} and "
                f"{meta_path.name}); train one with `poseagent rank train`"
            )
        metadata = RankerMetadata.model_validate_json(meta_path.read_text(encoding="utf-8"))
        if metadata.model_sha256 and metadata.model_sha256 != file_sha256(model_path):
            raise ValueError(
                f"{model_path} does not match the checksum in {meta_path}: the "
                "model and its metadata come from different training runs"
            )
        booster = xgb.Booster()
        booster.load_model(str(model_path))
        return cls(booster, metadata, unseen=unseen, source=str(model_path))

    def save(self, directory: str | Path) -> tuple[Path, Path]:
        """Write ``ranker.json`` and ``ranker.meta.json`` (with the model's checksum) into
        ``directory``; returns both paths."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        model_path = directory / MODEL_FILE
        meta_path = directory / METADATA_FILE
        self.booster.save_model(str(model_path))
        self.metadata = self.metadata.model_copy(
            update={"model_file": MODEL_FILE, "model_sha256": file_sha256(model_path)}
        )
        meta_path.write_text(self.metadata.model_dump_json(indent=2) + "\n", encoding="utf-8")
        self.source = str(model_path)
        return model_path, meta_path

    # ---- scoring ---------------------------------------------------------------------------

    @property
    def estimators(self) -> list[str]:
        """The estimators the model was trained on (its one-hot columns), in model order."""
        return list(self.metadata.estimators)

    def score_profiles(
        self, profiles: np.ndarray, estimators: Sequence[str] | None = None
    ) -> np.ndarray:
        """Scores of (P, F) profiles (columns = ``metadata.feature_names``) for the given known
        estimators (default: all the model knows); (P, M), higher is better. For evaluation."""
        names = self.estimators if estimators is None else list(estimators)
        index = [self._index[name] for name in names]
        X = design_matrix(profiles, index, len(self._index))
        scores = self.booster.inplace_predict(X, validate_features=False)
        return np.asarray(scores, dtype=np.float64).reshape(-1, len(index))

    def score(
        self, features: Mapping[str, float | None], candidates: Sequence[str]
    ) -> dict[str, float]:
        """Model scores of the candidates it knows (unknown ones are absent), one predict call."""
        check_schema(features)
        known = [name for name in candidates if name in self._index]
        if not known:
            return {}
        vector = feature_vector(features, self.metadata.feature_names)
        scores = self.score_profiles(vector[None, :], known)[0]
        return {name: float(s) for name, s in zip(known, scores, strict=True)}

    def plan(self, context: RouteContext) -> Route:
        scores = self.score(context.features, context.candidates)
        unseen = [name for name in context.candidates if name not in scores]
        order = {name: i for i, name in enumerate(context.candidates)}
        # Ties keep the candidates' (registry) order so equal scores give a stable route.
        route = sorted(scores, key=lambda name: (-scores[name], order[name]))
        reason = (
            f"learned ranker ({self.metadata.feature_group} features, "
            f"{len(scores)} of {len(context.candidates)} candidates scored)"
        )
        dropped: dict[str, str] = {}
        if unseen:
            why = "not seen in training (the model has no one-hot column for it)"
            if self.unseen == "last":
                route += unseen
                reason += f"; {why}, ranked last unscored: {unseen}"
            else:
                dropped = {name: why for name in unseen}
                reason += f"; {why}, dropped: {unseen}"
        if not route:
            raise ValueError(
                f"learned ranker: none of the candidates {context.candidates} was "
                f"seen in training ({self.estimators}) and unseen='drop'"
            )
        names = self.metadata.feature_names
        missing = int(np.isnan(feature_vector(context.features, names)).sum())
        if missing:
            reason += f"; {missing} of {len(names)} features missing (NaN)"
        return Route(route=route, scores=scores, dropped=dropped, reason=reason)

    def config(self) -> dict[str, Any]:
        meta = self.metadata
        return {
            "model": self.source,
            "model_sha256": meta.model_sha256,
            "feature_group": meta.feature_group,
            "feature_schema_version": meta.feature_schema_version,
            "estimators": meta.estimators,
            "unseen": self.unseen,
            "training_commit": meta.training.get("commit"),
        }


def _check_metadata(metadata: RankerMetadata) -> None:
    """Refuse a model built for another feature schema or with an inconsistent metadata file."""
    if metadata.format != METADATA_FORMAT:
        raise ValueError(
            f"unknown ranker metadata format {metadata.format!r} (expected {METADATA_FORMAT!r})"
        )
    if (
        metadata.feature_schema_version != FEATURE_SCHEMA_VERSION
        or metadata.feature_schema_hash != schema_hash()
    ):
        raise FeatureSchemaError(
            f"the ranker was trained on feature schema v{metadata.feature_schema_version} "
            f"(hash {metadata.feature_schema_hash}); this code has v{FEATURE_SCHEMA_VERSION} "
            f"(hash {schema_hash()}): retrain it with `poseagent rank train`"
        )
    check_schema(dict.fromkeys(metadata.feature_names))
    if not metadata.estimators or len(set(metadata.estimators)) != len(metadata.estimators):
        raise ValueError(f"ranker metadata needs distinct estimators, got {metadata.estimators}")


def resolve_model_paths(path: str | Path | None) -> tuple[Path, Path]:
    """(model file, metadata file) for a folder, a model file, or None (the shipped model)."""
    base = default_model_dir() if path is None else Path(path)
    if base.suffix == ".json" and not base.is_dir():
        return base, base.with_name(METADATA_FILE)
    return base / MODEL_FILE, base / METADATA_FILE
