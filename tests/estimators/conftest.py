"""Fixtures for the estimator tests: rendered scenes, an isolated weights environment."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from _estimator_scenes import SyntheticPair, render_pair

from tools.estimators.weights import ENV_ALLOW_DOWNLOAD, ENV_WEIGHTS


@pytest.fixture(scope="session")
def box_pair() -> SyntheticPair:
    """320x240 views of a textured box; camera 1 yawed 8°, pitched -3°, moved ~0.7 units."""
    return render_pair()


@pytest.fixture(autouse=True)
def offline_weights(
    monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """No user weights folder, no downloads, an empty torch hub cache: only packaged wheels."""
    monkeypatch.delenv(ENV_WEIGHTS, raising=False)
    monkeypatch.delenv(ENV_ALLOW_DOWNLOAD, raising=False)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path_factory.mktemp("torch_home")))
