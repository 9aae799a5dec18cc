"""The estimator contract and the one robust solver every correspondence estimator shares.

An :class:`Estimator` turns two RGB images and their intrinsics into a
:class:`~tools.core.candidate.PoseCandidate` (``cam1_from_cam0`` or a failure status) plus the
correspondences it used. Subclasses only produce matches (:meth:`Estimator._match`) at their own
working resolution; this module resizes, scales K, times the stages, runs
:func:`solve_relative_pose` and maps everything back to the original image frame, so all of them
share the same boundary behaviour: bad images become ``failed``/``degenerate`` values, never
exceptions.

Frames: ``points0``/``points1`` are pixels of image 0 / image 1 with pixel centres at integer
coordinates; poses are ``cam1_from_cam0`` (``x1 = R @ x0 + t``), the convention poselib returns
(checked by ``tests/estimators/test_solver.py`` on a synthetic scene).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Generic, NamedTuple, TypeVar, cast

import cv2
import numpy as np
import poselib
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from tools.core.candidate import Correspondences, EstimateStatus, PoseCandidate
from tools.core.images import (
    MIN_IMAGE_SIDE,
    ImageLoadError,
    load_rgb,
    to_original_pixels,
    to_rgb8,
)
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose, is_rotation, scale_intrinsics
from tools.estimators.weights import WeightSpec, WeightsUnavailableError, locate_weights

MIN_MATCHES = 5
"""The 5-point solver's minimal sample: fewer matches cannot determine an essential matrix."""


# --------------------------------------------------------------------------------------------
# The robust solver
# --------------------------------------------------------------------------------------------


class SolverOptions(BaseModel):
    """Options of :func:`solve_relative_pose` (poselib LO-RANSAC on the essential matrix).

    One set of defaults for every correspondence estimator, so candidate quality reflects the
    matches, not solver noise (DESIGN.md).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Sampson-style epipolar threshold, in pixels of the images the points are given in (the
    # estimator's working resolution); poselib divides it by the mean focal length internally.
    max_epipolar_error: float = Field(1.0, gt=0)
    # Upper bound on RANSAC iterations; the adaptive stopping rule usually ends far earlier.
    max_iterations: int = Field(10_000, ge=1)
    # Lower bound on RANSAC iterations, so a lucky early sample cannot stop the search.
    min_iterations: int = Field(1_000, ge=0)
    # Confidence of having drawn an all-inlier sample that the adaptive stopping rule targets.
    success_prob: float = Field(0.9999, gt=0, lt=1)
    # Final non-linear refinement of the pose on all inliers (Cauchy loss); off = LO-RANSAC only.
    refine: bool = True
    # A pose supported by fewer inliers is reported as degenerate: any 5 matches fit some
    # essential matrix exactly, so a handful of inliers is no evidence of a correct pose.
    min_inliers: int = Field(8, ge=MIN_MATCHES)
    # Median inlier displacement (pixels) below which the pair is degenerate: points that do not
    # move (identical or flat images matched onto themselves) leave the translation undefined.
    min_median_displacement: float = Field(0.5, ge=0)
    # Seed of poselib's RANSAC sampler: the same matches and seed give the same pose.
    seed: int = Field(0, ge=0)


class SolveResult(NamedTuple):
    """What :func:`solve_relative_pose` returns.

    ``pose`` is ``cam1_from_cam0`` (None unless ``status == "ok"``); ``inliers`` is an (N,) bool
    mask over the input matches; ``message`` explains a non-ok status.
    """

    pose: RelativePose | None
    inliers: np.ndarray
    status: EstimateStatus
    message: str


def _check_points(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.size == 0:
        return array.reshape(0, 2)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} has non-finite coordinates")
    return array


def check_intrinsics(K: np.ndarray | list[list[float]], name: str) -> np.ndarray:
    """Return K as a (3, 3) float array, or raise ValueError naming the bad value."""
    array = np.asarray(K, dtype=np.float64)
    if array.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 matrix, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} has non-finite entries: {array.tolist()}")
    if array[0, 0] <= 0 or array[1, 1] <= 0:
        raise ValueError(
            f"{name}: focal lengths must be > 0, got fx={array[0, 0]}, fy={array[1, 1]}"
        )
    if not np.allclose(array[2], [0.0, 0.0, 1.0]) or array[1, 0] != 0:
        raise ValueError(
            f"{name} must be upper triangular with last row [0, 0, 1], got {array.tolist()}"
        )
    return array


def _pinhole_camera(K: np.ndarray) -> dict[str, Any]:
    # width/height do not enter relative-pose estimation; poselib only needs them to be present.
    width, height = max(1, round(2 * K[0, 2])), max(1, round(2 * K[1, 2]))
    return {
        "model": "PINHOLE",
        "width": width,
        "height": height,
        "params": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
    }


def _remove_skew(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map points of a skewed camera into the skew-free camera with the same fx, fy, cx, cy.

    poselib's PINHOLE model has no skew term; re-projecting the bearings ``K^-1 x`` through the
    skew-free K is an exact change of image frame, so the pose is unchanged.
    """
    if K[0, 1] == 0:
        return points, K
    K_plain = K.copy()
    K_plain[0, 1] = 0.0
    homogeneous = np.column_stack([points, np.ones(len(points))])
    mapped = homogeneous @ (K_plain @ np.linalg.inv(K)).T
    return mapped[:, :2] / mapped[:, 2:], K_plain


def solve_relative_pose(
    points0: np.ndarray,
    points1: np.ndarray,
    K0: np.ndarray,
    K1: np.ndarray,
    options: SolverOptions | None = None,
) -> SolveResult:
    """Robustly estimate ``cam1_from_cam0`` from matched pixels with poselib's LO-RANSAC.

    Args:
        points0: (N, 2) pixels of image 0, matched row by row to ``points1``.
        points1: (N, 2) pixels of image 1.
        K0: 3×3 intrinsics of image 0 in the pixel frame of ``points0``.
        K1: 3×3 intrinsics of image 1 in the pixel frame of ``points1``.
        options: solver options; defaults to :class:`SolverOptions()`.

    Returns:
        A :class:`SolveResult`. Fewer than 5 matches or fewer than ``options.min_inliers``
        inliers give ``degenerate``; a non-finite or non-rotation result gives ``failed``.
        Translation is unit-norm (an essential matrix fixes only its direction).

    Raises:
        ValueError: for misuse — mismatched shapes, non-finite points, invalid K.
    """
    options = options or SolverOptions()
    points0 = _check_points(points0, "points0")
    points1 = _check_points(points1, "points1")
    if len(points0) != len(points1):
        raise ValueError(f"points0 and points1 differ in length: {len(points0)} vs {len(points1)}")
    K0 = check_intrinsics(K0, "K0")
    K1 = check_intrinsics(K1, "K1")
    n = len(points0)
    no_inliers = np.zeros(n, dtype=bool)
    if n < MIN_MATCHES:
        return SolveResult(
            None,
            no_inliers,
            "degenerate",
            f"only {n} matches; the 5-point solver needs at least {MIN_MATCHES}",
        )
    points0, K0 = _remove_skew(points0, K0)
    points1, K1 = _remove_skew(points1, K1)
    ransac = {
        "max_epipolar_error": options.max_epipolar_error,
        "max_iterations": options.max_iterations,
        "min_iterations": min(options.min_iterations, options.max_iterations),
        "success_prob": options.success_prob,
        "seed": options.seed,
    }
    # max_iterations=0 skips poselib's final bundle adjustment; RANSAC's local optimisation stays.
    bundle = {} if options.refine else {"max_iterations": 0}
    pose, info = poselib.estimate_relative_pose(
        points0, points1, _pinhole_camera(K0), _pinhole_camera(K1), ransac, bundle
    )
    inliers = np.asarray(info.get("inliers", []), dtype=bool)
    if inliers.shape != (n,):
        inliers = no_inliers
    num_inliers = int(inliers.sum())
    if num_inliers < options.min_inliers:
        return SolveResult(
            None,
            inliers,
            "degenerate",
            f"{num_inliers} inliers of {n} matches, fewer than the "
            f"{options.min_inliers} a pose needs",
        )
    displacement = float(np.median(np.linalg.norm(points1[inliers] - points0[inliers], axis=1)))
    if displacement < options.min_median_displacement:
        return SolveResult(
            None,
            inliers,
            "degenerate",
            f"matched points barely move (median {displacement:.2f} px): no "
            "baseline to estimate a translation from (identical images?)",
        )
    R, t = np.asarray(pose.R, dtype=np.float64), np.asarray(pose.t, dtype=np.float64)
    norm = float(np.linalg.norm(t))
    if not (np.all(np.isfinite(R)) and np.isfinite(norm) and norm > 1e-12 and is_rotation(R, 1e-6)):
        return SolveResult(None, inliers, "failed", "solver returned a non-finite or invalid pose")
    return SolveResult(RelativePose.from_Rt(R, t / norm), inliers, "ok", "")


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


class EstimatorConfig(BaseModel):
    """Options every estimator has. Subclasses add their own fields (one comment each)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Longer image side the estimator works at, in pixels; None keeps the file's size.
    long_side: int | None = Field(640, ge=MIN_IMAGE_SIDE)
    # Whether a smaller image is enlarged to long_side (False: only ever shrink).
    upscale: bool = False
    # Robust solver applied to the matches; the same defaults for every estimator.
    solver: SolverOptions = SolverOptions()
    # Explicit checkpoint file per weight role (e.g. {"matcher": "/w/aliked_lightglue.pth"});
    # roles left out go through the resolver (POSEAGENT_WEIGHTS, packaged wheels, download).
    weights: dict[str, Path] = Field(default_factory=dict)


def merge_config(
    config_model: type[EstimatorConfig],
    base: EstimatorConfig,
    overrides: Mapping[str, Any],
    estimator: str,
) -> EstimatorConfig:
    """``base`` with ``overrides`` applied; ``solver`` may be a partial dict merged into base's.

    Raises:
        ValueError: an unknown option (listing the valid ones) or an invalid value.
    """
    known = sorted(config_model.model_fields)
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ValueError(
            f"unknown option '{unknown[0]}' for estimator '{estimator}' (known: {', '.join(known)})"
        )
    merged = base.model_dump()
    for key, value in overrides.items():
        if key == "solver" and isinstance(value, Mapping):
            solver_known = sorted(SolverOptions.model_fields)
            bad = sorted(set(value) - set(solver_known))
            if bad:
                raise ValueError(
                    f"unknown solver option '{bad[0]}' for estimator '{estimator}' "
                    f"(known: {', '.join(solver_known)})"
                )
            merged["solver"] = {**merged["solver"], **value}
        elif isinstance(value, BaseModel):
            merged[key] = value.model_dump()
        else:
            merged[key] = value
    try:
        return config_model.model_validate(merged)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise ValueError(
            f"invalid option '{where}' for estimator '{estimator}': {first['msg']}"
        ) from e


# --------------------------------------------------------------------------------------------
# Results and helpers
# --------------------------------------------------------------------------------------------


class Availability(BaseModel):
    """Whether an estimator can run here, and why not (or where its weights come from)."""

    model_config = ConfigDict(frozen=True)

    available: bool
    reason: str


class EstimateResult(BaseModel):
    """An estimator's answer: the candidate, and the correspondences it solved on (if any)."""

    model_config = ConfigDict(frozen=True)

    candidate: PoseCandidate
    correspondences: Correspondences | None = None


@dataclass(frozen=True)
class Matches:
    """Matches an estimator found, in pixels of its WORKING images (after resizing).

    ``points0``/``points1``: (N, 2); ``scores``: (N,) matcher confidence or None when the
    matcher gives none; ``num_keypoints0/1``: detections per image (0 for detector-free methods
    that report matches only).
    """

    points0: np.ndarray
    points1: np.ndarray
    scores: np.ndarray | None = None
    num_keypoints0: int = 0
    num_keypoints1: int = 0

    @classmethod
    def empty(cls, num_keypoints0: int = 0, num_keypoints1: int = 0) -> Matches:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), None, num_keypoints0, num_keypoints1)


@dataclass
class StageTimer:
    """Wall-clock seconds per named stage; re-entering a stage adds to it."""

    seconds: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start


@dataclass(frozen=True)
class WorkingImage:
    """An image at an estimator's working resolution, with K and the scale back to the file."""

    image: np.ndarray
    K: np.ndarray
    scale: tuple[float, float]

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.image.shape[1], self.image.shape[0]


def working_image(
    image: np.ndarray, K: np.ndarray, long_side: int | None, upscale: bool, multiple: int = 1
) -> WorkingImage:
    """Resize ``image`` so its longer side is ``long_side`` and both sides are multiples of
    ``multiple`` (rounding each side separately), scaling K with the pixel-centre convention."""
    height, width = image.shape[:2]
    factor = 1.0
    if long_side is not None and (upscale or max(height, width) > long_side):
        factor = long_side / max(height, width)
    new_w = max(multiple, round(width * factor / multiple) * multiple)
    new_h = max(multiple, round(height * factor / multiple) * multiple)
    if (new_w, new_h) == (width, height):
        return WorkingImage(image, np.asarray(K, dtype=np.float64), (1.0, 1.0))
    interpolation = cv2.INTER_AREA if new_w < width else cv2.INTER_LINEAR
    resized = cv2.resize(image, (new_w, new_h), interpolation=interpolation)
    sx, sy = new_w / width, new_h / height
    return WorkingImage(resized, scale_intrinsics(K, sx, sy), (sx, sy))


def prepare_image(image: np.ndarray, name: str) -> np.ndarray:
    """Any array a caller may hand over → HxWx3 uint8 RGB; raises ImageLoadError when unusable.

    Only the lower size bound is checked: a huge array is simply shrunk to the working size.
    """
    if not isinstance(image, np.ndarray):
        raise ImageLoadError(f"{name}: expected a numpy array, got {type(image).__name__}")
    rgb = to_rgb8(image, name=name)
    height, width = rgb.shape[:2]
    if min(height, width) < MIN_IMAGE_SIDE:
        raise ImageLoadError(
            f"{name}: image is {width}x{height}, smaller than {MIN_IMAGE_SIDE} px on a side"
        )
    return rgb


def _finite(matches: Matches) -> Matches:
    """Drop matches with non-finite coordinates (a network's numerical accident must not reach
    the solver, which treats non-finite input as misuse)."""
    points0 = np.asarray(matches.points0, dtype=np.float64).reshape(-1, 2)
    points1 = np.asarray(matches.points1, dtype=np.float64).reshape(-1, 2)
    if len(points0) != len(points1):
        raise ValueError(
            f"estimator returned {len(points0)} points in image 0 but {len(points1)} in image 1"
        )
    keep = np.isfinite(points0).all(axis=1) & np.isfinite(points1).all(axis=1)
    scores = None if matches.scores is None else np.asarray(matches.scores, np.float64)[keep]
    return Matches(
        points0[keep], points1[keep], scores, matches.num_keypoints0, matches.num_keypoints1
    )


# --------------------------------------------------------------------------------------------
# The estimator contract
# --------------------------------------------------------------------------------------------


ConfigT = TypeVar("ConfigT", bound=EstimatorConfig)


class Estimator(ABC, Generic[ConfigT]):
    """A relative-pose estimator: configured once, then :meth:`estimate` per image pair.

    Subclasses set the class variables and implement :meth:`_match` (and :meth:`_load` when
    they need models). The constructor never loads or downloads anything; :meth:`setup` does,
    lazily, once per process (models are cached module-wide by weight path).
    """

    config_model: ClassVar[type[EstimatorConfig]] = EstimatorConfig
    default_name: ClassVar[str]
    # kind (handcrafted|learned), density (sparse|semi-dense|dense), detector, descriptor,
    # matcher (nn-ratio|mnn|lightglue|...); "resolution" is added from the config.
    base_traits: ClassVar[dict[str, str]] = {}
    # Working image sides are rounded to this multiple (networks with fixed strides).
    size_multiple: ClassVar[int] = 1

    def __init__(self, name: str | None = None, **overrides: Any) -> None:
        self.name = name or self.default_name
        # config_model is the runtime twin of ConfigT (a ClassVar cannot name a type variable).
        self.config: ConfigT = cast(
            ConfigT, merge_config(self.config_model, self.config_model(), overrides, self.name)
        )
        roles = set(self.weight_specs())
        bad_roles = sorted(set(self.config.weights) - roles)
        if bad_roles:
            raise ValueError(
                f"unknown weight role '{bad_roles[0]}' for estimator '{self.name}' "
                f"(known: {', '.join(sorted(roles)) or 'none'})"
            )
        self._models: Any = None

    # ---- description -----------------------------------------------------------------------

    @property
    def traits(self) -> dict[str, str]:
        side = self.config.long_side
        resolution = "native" if side is None else f"{side}px"
        return {**self.base_traits, "resolution": resolution}

    @property
    @abstractmethod
    def description(self) -> str:
        """One or two sentences for a planner: what the method is and when it tends to win."""

    # ---- weights and models ----------------------------------------------------------------

    def weight_specs(self) -> dict[str, WeightSpec]:
        """Checkpoint files by role (``extractor``, ``matcher``, ...); none for handcrafted."""
        return {}

    def availability(self) -> Availability:
        """Whether :meth:`setup` can succeed here, without loading or downloading anything."""
        if self._models is not None:
            return Availability(available=True, reason="loaded")
        reasons = []
        for role, spec in self.weight_specs().items():
            location = locate_weights(spec, self.config.weights.get(role))
            if not location.available:
                return Availability(available=False, reason=f"{role} weights: {location.reason}")
            reasons.append(f"{role}: {location.reason}")
        return Availability(available=True, reason="; ".join(reasons) or "no weights needed")

    def setup(self) -> None:
        """Load models once (idempotent). Raises WeightsUnavailableError when weights are absent."""
        if self._models is not None:
            return
        paths = {
            role: locate_weights(spec, self.config.weights.get(role)).resolve()
            for role, spec in self.weight_specs().items()
        }
        self._models = self._load(paths)

    def _load(self, weights: dict[str, Path]) -> Any:
        """Build the models from resolved checkpoint paths; the result is passed to _match via
        ``self._models``. Handcrafted estimators build their OpenCV objects here."""
        return True

    @abstractmethod
    def _match(self, image0: WorkingImage, image1: WorkingImage, timer: StageTimer) -> Matches:
        """Find matches between two working images (HxWx3 uint8 RGB), timing ``extract`` and
        ``match`` with ``timer``. Points are in working-image pixels."""

    # ---- running ---------------------------------------------------------------------------

    def _result(
        self, status: EstimateStatus, message: str, timer: StageTimer, start: float, **fields: Any
    ) -> EstimateResult:
        candidate = PoseCandidate(
            estimator=self.name,
            status=status,
            message=message,
            runtime_s=dict(timer.seconds),
            total_s=time.perf_counter() - start,
            **fields,
        )
        return EstimateResult(candidate=candidate)

    def estimate(
        self,
        image0_rgb: np.ndarray,
        image1_rgb: np.ndarray,
        K0: np.ndarray | list[list[float]],
        K1: np.ndarray | list[list[float]],
        *,
        seed: int | None = None,
    ) -> EstimateResult:
        """Estimate ``cam1_from_cam0`` for two images.

        Args:
            image0_rgb: image 0, HxW (gray), HxWx3 (RGB) or HxWx4 (RGBA); uint8, uint16 or float.
            image1_rgb: image 1, same conventions.
            K0: 3×3 intrinsics in pixels of ``image0_rgb`` as given.
            K1: 3×3 intrinsics in pixels of ``image1_rgb``.
            seed: overrides the solver seed for this call (e.g. a run's seed).

        Returns:
            An :class:`EstimateResult`; correspondences are in ORIGINAL image pixels. Bad images,
            missing weights and network errors become a non-ok status with a message.

        Raises:
            ValueError: malformed K (misuse, not a property of the images).
        """
        start = time.perf_counter()
        timer = StageTimer()
        K0 = check_intrinsics(K0, "K0")
        K1 = check_intrinsics(K1, "K1")
        try:
            rgb0 = prepare_image(image0_rgb, "image0")
            rgb1 = prepare_image(image1_rgb, "image1")
        except ImageLoadError as e:
            return self._result("failed", str(e), timer, start)
        try:
            if self._models is None:
                with timer.stage("setup"):
                    self.setup()
        except WeightsUnavailableError as e:
            return self._result("unavailable", str(e), timer, start)
        # Third-party networks and OpenCV raise assorted errors on odd inputs; a candidate must
        # stay a value, so any failure while matching is reported, with its type, as "failed".
        try:
            with timer.stage("extract"):
                work0 = working_image(
                    rgb0, K0, self.config.long_side, self.config.upscale, self.size_multiple
                )
                work1 = working_image(
                    rgb1, K1, self.config.long_side, self.config.upscale, self.size_multiple
                )
            matches = _finite(self._match(work0, work1, timer))
        except Exception as e:
            return self._result("failed", f"matching failed: {type(e).__name__}: {e}", timer, start)
        solver = (
            self.config.solver
            if seed is None
            else self.config.solver.model_copy(update={"seed": seed})
        )
        with timer.stage("solve"):
            solved = solve_relative_pose(matches.points0, matches.points1, work0.K, work1.K, solver)
        num_matches = len(matches.points0)
        num_inliers = int(solved.inliers.sum())
        scores = matches.scores
        correspondences = Correspondences.from_arrays(
            to_original_pixels(matches.points0, work0.scale),
            to_original_pixels(matches.points1, work1.scale),
            scores,
            solved.inliers,
        )
        candidate = PoseCandidate(
            estimator=self.name,
            status=solved.status,
            cam1_from_cam0=solved.pose,
            num_keypoints0=matches.num_keypoints0,
            num_keypoints1=matches.num_keypoints1,
            num_matches=num_matches,
            num_inliers=num_inliers,
            inlier_ratio=num_inliers / num_matches if num_matches else 0.0,
            mean_match_score=float(np.mean(scores)) if scores is not None and len(scores) else None,
            runtime_s=dict(timer.seconds),
            total_s=time.perf_counter() - start,
            message=solved.message,
        )
        return EstimateResult(candidate=candidate, correspondences=correspondences)

    def estimate_pair(self, pair: ImagePair, *, seed: int | None = None) -> EstimateResult:
        """Load the pair's images and run :meth:`estimate`; unreadable files → ``failed``."""
        start = time.perf_counter()
        timer = StageTimer()
        try:
            with timer.stage("load"):
                image0, image1 = load_rgb(pair.image0), load_rgb(pair.image1)
        except ImageLoadError as e:
            return self._result("failed", str(e), timer, start)
        result = self.estimate(image0, image1, pair.K0_matrix, pair.K1_matrix, seed=seed)
        runtime = {**timer.seconds, **result.candidate.runtime_s}
        candidate = result.candidate.model_copy(
            update={"runtime_s": runtime, "total_s": time.perf_counter() - start}
        )
        return EstimateResult(candidate=candidate, correspondences=result.correspondences)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
