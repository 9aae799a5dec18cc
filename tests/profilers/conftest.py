"""Fixtures for the profiler tests: generated pairs with known properties, one shared agent.

``_profile_scenes`` is a plain module on ``sys.path`` (pytest runs with
``--import-mode=importlib``, which does not add test folders) because tests call its generators
with their own parameters.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

import _profile_scenes as scenes  # noqa: E402

from agents.profiling_agent import PairProfile, ProfilingAgent  # noqa: E402
from poseagent.tables.builder import configure_threads  # noqa: E402
from tools.estimators.weights import ENV_ALLOW_DOWNLOAD, ENV_WEIGHTS  # noqa: E402


@pytest.fixture(autouse=True)
def offline_weights(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only packaged weights: no user folder, no downloads."""
    monkeypatch.delenv(ENV_WEIGHTS, raising=False)
    monkeypatch.delenv(ENV_ALLOW_DOWNLOAD, raising=False)


@pytest.fixture(scope="session", autouse=True)
def single_thread() -> None:
    """One intra-op thread: on a shared CI box torch's default pool oversubscribes the cores and
    makes XFeat several times slower, not faster."""
    configure_threads(1)


@pytest.fixture(scope="session")
def agent() -> ProfilingAgent:
    """The default agent, set up once (XFeat loads in about a second)."""
    profiling_agent = ProfilingAgent()
    profiling_agent.setup()
    return profiling_agent


@pytest.fixture(scope="session")
def base_image() -> np.ndarray:
    return scenes.texture(5)


@pytest.fixture(scope="session")
def rotation_pair() -> scenes.Pair:
    return scenes.rotation_pair()


@pytest.fixture(scope="session")
def two_plane_pair() -> scenes.Pair:
    return scenes.two_plane_pair()


@pytest.fixture(scope="session")
def rotation_profile(agent: ProfilingAgent, rotation_pair: scenes.Pair) -> PairProfile:
    return agent.profile_arrays(rotation_pair.image0, rotation_pair.image1, scenes.K, scenes.K)


@pytest.fixture(scope="session")
def two_plane_profile(agent: ProfilingAgent, two_plane_pair: scenes.Pair) -> PairProfile:
    return agent.profile_arrays(two_plane_pair.image0, two_plane_pair.image1, scenes.K, scenes.K)


@pytest.fixture(scope="session")
def identical_profile(agent: ProfilingAgent, base_image: np.ndarray) -> PairProfile:
    return agent.profile_arrays(base_image, base_image, scenes.K, scenes.K)
