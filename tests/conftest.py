"""Test-wide guards: no test may reach the network or need ../shared."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "poseagent" / "sample" / "tum_fr3_office_small"


class NetworkBlockedError(RuntimeError):
    pass


@pytest.fixture(autouse=True)
def _block_network(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Any outbound connection fails loudly; AF_UNIX sockets (multiprocessing) still work."""
    real_connect = socket.socket.connect

    def guarded_connect(self: socket.socket, address: object) -> None:
        if self.family == socket.AF_UNIX:
            return real_connect(self, address)  # type: ignore[arg-type]
        raise NetworkBlockedError(f"tests must not use the network (tried {address!r})")

    monkeypatch.setattr(socket.socket, "connect", guarded_connect)
    yield


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    """The bundled real sample set (TUM fr3, CC BY 4.0) shipped inside the package."""
    return SAMPLE_DIR
