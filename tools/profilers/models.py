"""``profile_models``: the pluggable slot for real pretrained scene models (CLIP, DINOv2, ...).

The paper's profile used CLIP (scene type), DINOv2 (appearance change) and SegFormer (semantic
ratios). Their weights cannot be had offline here, so the schema reserves ``model_*`` features
that are NaN unless a user plugs a model in. A model is a :class:`SceneModel`: it declares which
``model_*`` features it ``provides`` and computes them from the shared
:class:`~tools.profilers.images.PairImages`.

Plugging one in, either explicitly::

    agent = ProfilingAgent(tools=default_profilers(scene_models=[MyClip("/weights/clip.pt")]))

or from an installed package through the entry-point group ``poseagent.scene_models`` (the
value is a zero-argument factory returning a :class:`SceneModel`)::

    [project.entry-points."poseagent.scene_models"]
    clip_indoor = "my_pkg.clip:ClipIndoorModel"

Like the estimators, a model's constructor never loads or downloads: :meth:`SceneModel.setup`
loads once, and :meth:`SceneModel.availability` says (cheaply) whether it can.
"""

from __future__ import annotations

import importlib.metadata
import logging
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import ClassVar

from agentkit.tool import ToolContext
from tools.profilers.base import ProfileResult, ProfilerTool, feature_output_model
from tools.profilers.images import PairImages
from tools.profilers.schema import tool_feature_names

ENTRY_POINT_GROUP = "poseagent.scene_models"
MODEL_FEATURES = tuple(tool_feature_names("profile_models"))

logger = logging.getLogger(__name__)

ModelsOutput = feature_output_model("profile_models", "ModelsOutput")


class SceneModel(ABC):
    """A user-supplied pretrained model that fills some of the ``model_*`` features.

    Subclasses set ``name`` and ``provides`` (a subset of :data:`MODEL_FEATURES`) and implement
    :meth:`availability` and :meth:`features`; :meth:`setup` loads weights once.
    """

    name: ClassVar[str]
    provides: ClassVar[tuple[str, ...]]

    @abstractmethod
    def availability(self) -> tuple[bool, str]:
        """(available, reason) without loading anything, e.g. whether the checkpoint exists."""

    def setup(self) -> None:  # noqa: B027  (an optional hook: most test doubles load nothing)
        """Load the model (idempotent). Raise to report it unavailable."""

    @abstractmethod
    def features(self, images: PairImages) -> Mapping[str, float]:
        """Values for (some of) ``provides`` from the two profile views."""


def check_model(model: SceneModel) -> None:
    """Reject a model that claims features outside the slot, naming them."""
    unknown = sorted(set(model.provides) - set(MODEL_FEATURES))
    if unknown:
        raise ValueError(
            f"scene model '{model.name}' provides unknown features {unknown} "
            f"(known: {', '.join(MODEL_FEATURES)})"
        )


def discover_scene_models() -> list[SceneModel]:
    """Scene models registered by installed packages (a broken plugin is logged and skipped)."""
    models = []
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            model = entry.load()()
            check_model(model)
            models.append(model)
        except Exception as e:  # a third-party plugin may fail in any way; keep the others
            logger.warning(
                "skipping scene model plugin %s: %s: %s", entry.name, type(e).__name__, e
            )
    return models


class ModelsProfiler(ProfilerTool):
    """Runs the plugged-in scene models; their features stay NaN when none is available."""

    tool_name = "profile_models"
    output_model = ModelsOutput

    def __init__(self, models: Sequence[SceneModel] | None = None) -> None:
        super().__init__(
            "Features of user-supplied pretrained scene models (CLIP indoor "
            "probability, SegFormer semantic ratios, DINOv2 embedding distance); "
            "NaN when no model is installed."
        )
        self.models = list(discover_scene_models() if models is None else models)
        for model in self.models:
            check_model(model)
        self._ready: list[SceneModel] | None = None
        self._skipped: list[str] = []

    def setup(self) -> None:
        if self._ready is not None:
            return
        self._ready = []
        for model in self.models:
            available, reason = model.availability()
            if not available:
                self._skipped.append(f"{model.name}: {reason}")
                continue
            try:
                model.setup()
                self._ready.append(model)
            except Exception as e:  # a user model's loader may fail in any way
                self._skipped.append(f"{model.name}: setup failed: {type(e).__name__}: {e}")

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        self.setup()
        assert self._ready is not None
        if not self._ready:
            reason = "; ".join(self._skipped) or "no scene model installed"
            return ProfileResult(
                {}, "unavailable", f"{reason} (see tools/profilers/models.py): model_* are NaN"
            )
        values: dict[str, float] = {}
        problems = list(self._skipped)
        for model in self._ready:
            # One user model failing on a pair must not cost the other models' features.
            try:
                produced = model.features(images)
            except Exception as e:
                problems.append(f"{model.name}: {type(e).__name__}: {e}")
                continue
            values.update(
                {name: value for name, value in produced.items() if name in model.provides}
            )
        return ProfileResult(values, "ok", "; ".join(problems))
