"""The one list of pose estimators: name → how to build it, and whether it is in the default set.

Built-in entries name their class as ``"module:attribute"`` and are imported only when created,
so listing names (the CLI's ``--estimator`` choices) does not import torch.

Plugins
-------
A package adds estimators without editing this one by declaring entry points in the group
``poseagent.estimators``; the entry's name is the estimator name and its value a
``"module:factory"`` whose call with keyword overrides returns an
:class:`~tools.estimators.base.Estimator`::

    # pyproject.toml of a plugin package
    [project.entry-points."poseagent.estimators"]
    superglue_outdoor = "my_pkg.superglue:SuperGlueOutdoor"

    # my_pkg/superglue.py
    class SuperGlueOutdoor(Estimator[SuperGlueConfig]):
        default_name = "superglue_outdoor"
        def weight_specs(self): return {"matcher": WeightSpec(filename="superglue_outdoor.pth")}
        def _load(self, weights): ...   # build the network from weights["matcher"]
        def _match(self, image0, image1, timer): ...   # return Matches in working pixels

The factory is called as ``factory(name=<entry name>, **overrides)``. Plugins are never in the
default set; a plugin whose name collides with a built-in is ignored (with a warning), so a
third-party package cannot silently replace a built-in estimator.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from tools.estimators.base import Estimator

ENTRY_POINT_GROUP = "poseagent.estimators"

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EstimatorSpec:
    """How to build one registry entry.

    ``target`` is ``"module:attribute"`` (a class or factory called as
    ``target(name=name, **defaults, **overrides)``); ``defaults`` are this entry's option
    values (e.g. ``long_side=1024`` for a second resolution of one method); ``default`` says
    whether it belongs to :data:`DEFAULT_ESTIMATORS`; ``source`` is ``builtin`` or the plugin's
    distribution.
    """

    name: str
    target: str
    defaults: Mapping[str, Any] = field(default_factory=dict)
    default: bool = False
    source: str = "builtin"

    def factory(self) -> Callable[..., Estimator[Any]]:
        module_name, _, attribute = self.target.partition(":")
        if not module_name or not attribute:
            raise ValueError(
                f"estimator '{self.name}': target {self.target!r} is not 'module:attribute'"
            )
        module = importlib.import_module(module_name)
        factory: Callable[..., Estimator[Any]] = getattr(module, attribute)
        return factory


_PACKAGE = "tools.estimators"

BUILTIN_ESTIMATORS: tuple[EstimatorSpec, ...] = (
    EstimatorSpec("sift", f"{_PACKAGE}.sift:SiftEstimator", default=True),
    EstimatorSpec("orb_teblid", f"{_PACKAGE}.orb_teblid:OrbTeblidEstimator", default=True),
    # Registered but not in the default set: on 80 pairs of four sets it never improved the
    # oracle of the others (first out in backward elimination; see benchmarks/).
    EstimatorSpec("akaze", f"{_PACKAGE}.akaze:AkazeEstimator", default=False),
    EstimatorSpec("xfeat", f"{_PACKAGE}.xfeat:XFeatEstimator", default=True),
    EstimatorSpec("xfeat_star", f"{_PACKAGE}.xfeat_star:XFeatStarEstimator", default=True),
    EstimatorSpec(
        "xfeat_lighterglue", f"{_PACKAGE}.xfeat_lighterglue:XFeatLighterGlueEstimator", default=True
    ),
    EstimatorSpec(
        "aliked_lightglue", f"{_PACKAGE}.aliked_lightglue:AlikedLightGlueEstimator", default=True
    ),
    EstimatorSpec(
        "aliked_lightglue_1024",
        f"{_PACKAGE}.aliked_lightglue:AlikedLightGlueEstimator",
        # upscale: 1024 px on every set, as the paper's SuperGlue-1600 is; on 640x480 TUM this
        # made it the best single estimator (AUC@5 0.80 vs 0.70 without) instead of a duplicate.
        defaults={"long_side": 1024, "upscale": True},
        default=True,
    ),
    EstimatorSpec(
        "disk_lightglue", f"{_PACKAGE}.disk_lightglue:DiskLightGlueEstimator", default=True
    ),
    # Adapter for the paper's LoFTR: real loading code, weights supplied by the user.
    EstimatorSpec("loftr", f"{_PACKAGE}.loftr:LoftrEstimator", default=False),
)

DEFAULT_ESTIMATORS: tuple[str, ...] = tuple(
    spec.name for spec in BUILTIN_ESTIMATORS if spec.default
)
"""The estimators a candidate table is built from, in a stable order."""


def _entry_points() -> Iterable[importlib.metadata.EntryPoint]:
    return importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)


def plugin_estimators() -> list[EstimatorSpec]:
    """Entry points of the ``poseagent.estimators`` group, read now (not imported)."""
    builtin = {spec.name for spec in BUILTIN_ESTIMATORS}
    specs = []
    for entry in _entry_points():
        if entry.name in builtin:
            logger.warning(
                "ignoring plugin estimator %r (%s): the name belongs to a built-in",
                entry.name,
                entry.value,
            )
            continue
        distribution = getattr(entry, "dist", None)
        source = f"plugin {distribution.name}" if distribution is not None else "plugin"
        specs.append(EstimatorSpec(entry.name, entry.value, default=False, source=source))
    return specs


def registered_estimators() -> dict[str, EstimatorSpec]:
    """Every estimator by name: built-ins first (registry order), then plugins (sorted)."""
    specs = {spec.name: spec for spec in BUILTIN_ESTIMATORS}
    for spec in sorted(plugin_estimators(), key=lambda s: s.name):
        specs.setdefault(spec.name, spec)
    return specs


def estimator_names() -> list[str]:
    """Names of every registered estimator (built-ins and plugins)."""
    return list(registered_estimators())


def create_estimator(name: str, **overrides: Any) -> Estimator[Any]:
    """Build the estimator registered as ``name`` with option ``overrides``.

    Raises:
        ValueError: unknown name (listing the known ones), or an unknown/invalid option.
        TypeError: a plugin factory that does not return an Estimator.
    """
    specs = registered_estimators()
    spec = specs.get(name)
    if spec is None:
        known = ", ".join(sorted(specs))
        raise ValueError(f"unknown estimator '{name}' (known: {known})")
    estimator = spec.factory()(name=name, **{**spec.defaults, **overrides})
    if not isinstance(estimator, Estimator):
        raise TypeError(
            f"estimator '{name}' ({spec.target}) returned "
            f"{type(estimator).__name__}, not an Estimator"
        )
    return estimator


def default_estimators(**overrides: Any) -> list[Estimator[Any]]:
    """One instance of each of :data:`DEFAULT_ESTIMATORS`."""
    return [create_estimator(name, **overrides) for name in DEFAULT_ESTIMATORS]
