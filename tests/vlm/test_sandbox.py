"""The sandbox contains what model-written code may do (real subprocesses, no network reached).

The network test needs no outside host: it listens on the test's own loopback and checks the
sandboxed program cannot connect to it (with a kernel network namespace it has no loopback).
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest

from agents.sandbox import Sandbox, SandboxLimits, detect_isolation
from tools.core.pair import ImagePair

FAST = SandboxLimits(wall_time_s=4.0, cpu_time_s=2, memory_bytes=1024**3, max_output_bytes=4096)


@pytest.fixture
def sandbox(sample_pair: ImagePair) -> Sandbox:
    return Sandbox({"image0.png": sample_pair.image0, "image1.png": sample_pair.image1}, FAST)


def test_the_folder_holds_only_the_images_and_numpy_cv2_work(sandbox: Sandbox) -> None:
    result = sandbox.run(
        "import os, cv2\nprint(sorted(os.listdir('.')))\nprint(cv2.imread('image0.png').shape)"
    )
    assert result.exit_code == 0, result.stderr
    assert result.stdout.splitlines() == ["['image0.png', 'image1.png']", "(480, 640, 3)"]


def test_each_call_gets_a_fresh_folder(sandbox: Sandbox) -> None:
    assert sandbox.run("open('left.txt', 'w').write('x')").exit_code == 0
    assert "left.txt" not in sandbox.run("import os; print(os.listdir('.'))").stdout


def test_an_infinite_loop_is_stopped(sandbox: Sandbox) -> None:
    started = time.perf_counter()
    result = sandbox.run("while True:\n    pass")
    assert result.exit_code != 0 and result.limit_hit in ("cpu_time", "wall_time")
    assert time.perf_counter() - started < FAST.wall_time_s + 3


def test_a_memory_hog_hits_the_memory_limit(sample_pair: ImagePair) -> None:
    # The hog zero-fills ~1 GiB before the limit stops it: well under a second normally, but on
    # a loaded machine the page faults once took over FAST's 2 CPU seconds, and the CPU limit
    # (correctly reported as such) fired first. This test is about memory, so CPU gets room.
    limits = SandboxLimits(wall_time_s=30.0, cpu_time_s=20, memory_bytes=1024**3)
    sandbox = Sandbox({"image0.png": sample_pair.image0}, limits)
    result = sandbox.run("hog = []\nwhile True:\n    hog.append(bytearray(50_000_000))")
    assert result.exit_code != 0 and "MemoryError" in result.stderr, (
        result.exit_code,
        result.limit_hit,
        result.stderr[-500:],
    )


def test_a_fork_loop_is_contained_and_killed(sandbox: Sandbox) -> None:
    code = "import os\nwhile True:\n    try:\n        os.fork()\n    except OSError:\n        pass"
    started = time.perf_counter()
    result = sandbox.run(code)
    assert result.exit_code != 0
    assert time.perf_counter() - started < FAST.wall_time_s + 5
    time.sleep(0.2)
    # Nothing of it survives: no sandboxed interpreter (python -I -) is left running.
    assert [pid for pid in os.listdir("/proc") if pid.isdigit() and _is_sandboxed(pid)] == []


def _is_sandboxed(pid: str) -> bool:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return argv[1:3] == [b"-I", b"-"]


def test_a_file_outside_the_folder_is_unreachable(tmp_path: Path, sample_pair: ImagePair) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP SECRET")
    secret.chmod(0o600)
    base = tmp_path / "base"
    base.mkdir()
    sandbox = Sandbox({"image0.png": sample_pair.image0}, FAST)
    # Run from a folder two levels below tmp_path, as the real folder sits below the temp dir.
    import tempfile

    old = tempfile.tempdir
    tempfile.tempdir = str(base)
    try:
        result = sandbox.run("print(open('../../secret.txt').read())")
    finally:
        tempfile.tempdir = old
    if sandbox.isolation == "python":
        pytest.skip("no namespaces/uid change here: file isolation needs them")
    assert "TOP SECRET" not in result.stdout and result.exit_code != 0
    assert "Permission" in result.stderr or "No such file" in result.stderr


def test_the_parent_environment_and_its_secrets_are_not_inherited(
    sandbox: Sandbox, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ANTHROPIC_API_KEY", "sk-ant-FAKE-secret")
    code = (
        "import os\nprint(sorted(os.environ))\n"
        f"try:\n    print(open('/proc/{os.getpid()}/environ').read())\n"
        "except OSError as e:\n    print('blocked', type(e).__name__)"
    )
    result = sandbox.run(code)
    assert "ANTHROPIC_API_KEY" not in result.stdout and "sk-ant" not in result.stdout


def test_a_network_socket_cannot_connect(sandbox: Sandbox) -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)  # listening only: no connect here
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    try:
        code = (
            "import socket\n"
            "try:\n"
            f"    socket.create_connection(('127.0.0.1', {port}), timeout=2)\n"
            "    print('CONNECTED')\n"
            "except OSError as e:\n"
            "    print('blocked', e)\n"
        )
        result = sandbox.run(code)
    finally:
        server.close()
    assert "CONNECTED" not in result.stdout and "blocked" in result.stdout


def test_the_kernel_blocks_the_network_even_past_the_python_guard(sandbox: Sandbox) -> None:
    if sandbox.isolation == "python":
        pytest.skip("no network namespace on this machine")
    code = (
        "import _socket\n"  # the C module, under the prelude's Python-level guard
        "s = _socket.socket(_socket.AF_INET, _socket.SOCK_STREAM)\n"
        "try:\n    s.connect(('1.1.1.1', 53))\n    print('CONNECTED')\n"
        "except OSError as e:\n    print('blocked', e.errno)\n"
    )
    result = sandbox.run(code)
    assert "blocked" in result.stdout, result.stderr


def test_printing_100_mb_is_truncated(sandbox: Sandbox) -> None:
    result = sandbox.run("import sys\nsys.stdout.write('x' * 100_000_000)")
    assert result.truncated and result.stdout_bytes == 100_000_000
    assert len(result.stdout) < FAST.max_output_bytes + 200


def test_isolation_is_probed_and_the_python_fallback_still_blocks_sockets(
    sample_pair: ImagePair,
) -> None:
    assert detect_isolation() in ("namespaces", "userns", "python")
    weak = Sandbox({}, FAST, isolation="python")
    result = weak.run(
        "import socket\ntry:\n    socket.socket()\nexcept PermissionError as e:\n    print(e)"
    )
    assert "network access is disabled" in result.stdout and result.isolation == "python"
