"""The registry: names, defaults, configuration merging, plugins through entry points."""

from __future__ import annotations

import importlib.metadata
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tools.estimators import registry
from tools.estimators.base import Estimator
from tools.estimators.registry import (
    DEFAULT_ESTIMATORS,
    ENTRY_POINT_GROUP,
    create_estimator,
    estimator_names,
)

REQUIRED_TRAITS = {"kind", "density", "matcher", "resolution"}


def test_default_set_has_at_least_eight_complementary_estimators() -> None:
    assert len(DEFAULT_ESTIMATORS) >= 8
    assert len(set(DEFAULT_ESTIMATORS)) == len(DEFAULT_ESTIMATORS)
    traits = [create_estimator(name).traits for name in DEFAULT_ESTIMATORS]
    assert {t["kind"] for t in traits} == {"handcrafted", "learned"}
    assert {"sparse", "semi-dense"} <= {t["density"] for t in traits}
    assert len({t["resolution"] for t in traits}) >= 2


@pytest.mark.parametrize("name", estimator_names())
def test_every_estimator_is_described(name: str) -> None:
    estimator = create_estimator(name)
    assert isinstance(estimator, Estimator)
    assert estimator.name == name
    assert set(estimator.traits) >= REQUIRED_TRAITS
    assert len(estimator.description) > 40


def test_one_module_registered_at_two_resolutions() -> None:
    small = create_estimator("aliked_lightglue")
    large = create_estimator("aliked_lightglue_1024")
    assert type(small) is type(large)
    assert small.config.long_side == 640
    assert large.config.long_side == 1024
    assert large.traits["resolution"] == "1024px"
    assert "1024" in large.description


def test_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(ValueError) as error:
        create_estimator("sift2")
    message = str(error.value)
    assert message.startswith("unknown estimator 'sift2' (known: akaze, aliked_lightglue, ")
    for name in DEFAULT_ESTIMATORS:
        assert name in message


def test_overrides_are_merged_and_unknown_options_fail_with_the_valid_ones() -> None:
    estimator = create_estimator("sift", ratio=0.7, solver={"max_epipolar_error": 2.0})
    assert estimator.config.ratio == 0.7
    assert estimator.config.solver.max_epipolar_error == 2.0
    assert estimator.config.solver.seed == 0  # untouched solver fields keep their defaults
    with pytest.raises(
        ValueError,
        match=r"unknown option 'ratoi' for estimator 'sift' "
        r"\(known: .*ratio.*\)",
    ):
        create_estimator("sift", ratoi=0.7)
    with pytest.raises(ValueError, match=r"unknown solver option 'sed'.*known: .*seed"):
        create_estimator("sift", solver={"sed": 1})
    with pytest.raises(ValueError, match="invalid option 'ratio'"):
        create_estimator("sift", ratio=3.0)
    with pytest.raises(ValueError, match="unknown weight role 'detector'"):
        create_estimator("xfeat", weights={"detector": "/nowhere.pt"})


def test_config_is_frozen() -> None:
    estimator = create_estimator("akaze")
    with pytest.raises(ValueError):
        estimator.config.long_side = 10


PLUGIN_SOURCE = textwrap.dedent("""
    from typing import Any, ClassVar
    import numpy as np
    from tools.estimators.base import Estimator, EstimatorConfig, Matches

    class FakeConfig(EstimatorConfig):
        # how many fake matches to return
        count: int = 3

    class FakeEstimator(Estimator[FakeConfig]):
        config_model: ClassVar[type[EstimatorConfig]] = FakeConfig
        default_name: ClassVar[str] = "fake"
        base_traits: ClassVar[dict[str, str]] = {
            "kind": "learned", "density": "dense", "matcher": "none"}

        @property
        def description(self) -> str:
            return "A fake plugin estimator used by the registry test suite only."

        def _match(self, image0: Any, image1: Any, timer: Any) -> Matches:
            points = np.zeros((self.config.count, 2))
            return Matches(points, points)

    def make(**overrides: Any) -> FakeEstimator:
        return FakeEstimator(**overrides)
""")


def test_plugin_entry_points_register_estimators(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    (tmp_path / "fake_pose_plugin.py").write_text(PLUGIN_SOURCE)
    monkeypatch.syspath_prepend(str(tmp_path))
    entries = [
        importlib.metadata.EntryPoint("fake_pose", "fake_pose_plugin:make", ENTRY_POINT_GROUP),
        # a plugin may not replace a built-in
        importlib.metadata.EntryPoint("sift", "fake_pose_plugin:make", ENTRY_POINT_GROUP),
    ]

    def fake_entry_points(group: str) -> list[importlib.metadata.EntryPoint]:
        return entries if group == ENTRY_POINT_GROUP else []

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    assert "fake_pose" in estimator_names()
    assert registry.registered_estimators()["fake_pose"].default is False
    assert "fake_pose" not in DEFAULT_ESTIMATORS
    plugin = create_estimator("fake_pose", count=4)
    assert plugin.name == "fake_pose"
    assert plugin.config.count == 4
    assert type(create_estimator("sift")).__name__ == "SiftEstimator"
    result = plugin.estimate(
        np.zeros((40, 40, 3), np.uint8), np.zeros((40, 40, 3), np.uint8), np.eye(3), np.eye(3)
    )
    assert result.candidate.status == "degenerate"


def test_plugin_that_returns_something_else_is_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    entry = importlib.metadata.EntryPoint("not_an_estimator", "builtins:dict", ENTRY_POINT_GROUP)
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda group: [entry] if group == ENTRY_POINT_GROUP else [],
    )
    with pytest.raises(TypeError, match="not an Estimator"):
        create_estimator("not_an_estimator")


def test_listing_names_does_not_import_torch() -> None:
    # The CLI builds its --estimator choices from the registry at start-up.
    import subprocess
    import sys

    code = (
        "import sys; from tools.estimators.registry import estimator_names; "
        "assert estimator_names(); print('torch' in sys.modules)"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
