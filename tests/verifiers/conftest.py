"""Fixtures for the verifier tests: synthetic scenes on ``sys.path``, offline weights, one thread.

``_verifier_scenes`` is a plain module on ``sys.path`` (pytest runs with
``--import-mode=importlib``, which does not add test folders).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from poseagent.tables.builder import configure_threads  # noqa: E402
from tools.estimators.weights import ENV_ALLOW_DOWNLOAD, ENV_WEIGHTS  # noqa: E402


@pytest.fixture(autouse=True)
def offline_weights(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only packaged weights: no user folder, no downloads."""
    monkeypatch.delenv(ENV_WEIGHTS, raising=False)
    monkeypatch.delenv(ENV_ALLOW_DOWNLOAD, raising=False)


@pytest.fixture(scope="session", autouse=True)
def single_thread() -> None:
    """One intra-op thread (the CI box is shared; more threads only oversubscribe it)."""
    configure_threads(1)
