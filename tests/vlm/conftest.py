"""Shared fixtures of the VLM baseline tests. Every response here is a FAKE (agents.vlm.fake)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import pytest

from agents.vlm.client import VLMClient, VLMConfig
from agents.vlm.fake import FakeStep, FakeTransport
from tools.core.dataset import load_dataset
from tools.core.pair import ImagePair

FAST_ESTIMATORS = ["sift", "orb_teblid"]


class Sleeps(list[float]):
    """Records backoff waits instead of sleeping."""

    def __call__(self, seconds: float) -> None:
        self.append(seconds)


@pytest.fixture
def sleeps() -> Sleeps:
    return Sleeps()


class ClientFactory(Protocol):
    def __call__(
        self, steps: list[FakeStep], **settings: Any
    ) -> tuple[VLMClient, FakeTransport]: ...


@pytest.fixture
def make_client(sleeps: Sleeps) -> ClientFactory:
    """A client over a FakeTransport replaying ``steps`` (no network, no key, no waiting)."""

    def build(steps: list[FakeStep], **settings: Any) -> tuple[VLMClient, FakeTransport]:
        transport = FakeTransport(steps)
        config = replace(
            VLMConfig(model="claude-test", max_retries=2, image_long_side=256), **settings
        )
        return VLMClient(config, transport, sleep=sleeps), transport

    return build


@pytest.fixture(scope="session")
def sample_pair(sample_dir: Path) -> ImagePair:
    return load_dataset(sample_dir).pairs[0]
