"""A sandbox for model-written Python: one fresh subprocess per call, in a folder of its own.

What each call gets (and what the tests in ``tests/vlm/test_sandbox.py`` check it contains):

- a fresh temporary folder holding only the files it is given (the two images), deleted after;
- the program on stdin (``python -I -``), so no script file sits next to the images and the
  interpreter ignores ``PYTHON*`` variables and the user site;
- a minimal environment (``PATH``, ``HOME`` = the folder, single-threaded BLAS): no API key or
  other secret of the parent is inherited;
- resource limits set in the child before ``exec``: CPU seconds (``RLIMIT_CPU``), address space
  (``RLIMIT_AS``), largest file (``RLIMIT_FSIZE``), process count (``RLIMIT_NPROC``), no core dumps;
- a wall-clock limit, after which the whole process group is killed;
- stdout/stderr read concurrently and truncated to a byte cap (the rest is counted, not kept).

Isolation is layered by what the machine allows, probed once and recorded with every result:

- ``namespaces`` (root): ``unshare --net --pid --mount --mount-proc --kill-child`` then
  ``setpriv`` to ``nobody``. The kernel gives the program no network interface but a down
  loopback, a PID namespace whose processes all die with its init (a fork bomb cannot escape the
  kill), a private ``/proc``, and an unprivileged uid, so files of the parent's user outside the
  folder (``../..``, ``/proc/<parent>/environ``) are unreadable and ``RLIMIT_NPROC`` is enforced.
- ``userns`` (not root, user namespaces allowed): the same namespaces via ``--map-root-user``,
  without the uid change.
- ``python`` (neither): a prelude that replaces ``socket.socket`` (a Python-level block only) and
  a new session killed as a group. Weaker; the result says so.
"""

from __future__ import annotations

import contextlib
import functools
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal

from pydantic import BaseModel, ConfigDict, Field

Isolation = Literal["namespaces", "userns", "python"]

NOBODY_UID = 65534
NOBODY_GID = 65534

# Prepended to every program: a Python-level network block. With namespaces it is redundant
# (there is no route anyway); without them it is the only block, and the result says so.
_SOCKET_PRELUDE = """\
import socket as _sandbox_socket
class _SandboxBlockedSocket(_sandbox_socket.socket):
    def __init__(self, family=-1, *args, **kwargs):
        if family != _sandbox_socket.AF_UNIX:
            raise PermissionError("network access is disabled in the sandbox")
        super().__init__(family, *args, **kwargs)
_sandbox_socket.socket = _SandboxBlockedSocket
del _SandboxBlockedSocket
"""


@dataclass(frozen=True)
class SandboxLimits:
    """Per-call limits. Memory is the address-space limit (numpy/OpenCV need ~1 GiB to import)."""

    wall_time_s: float = 60.0
    cpu_time_s: int = 60
    memory_bytes: int = 2 * 1024**3
    max_file_bytes: int = 256 * 1024**2
    max_processes: int = 64
    max_output_bytes: int = 16 * 1024

    def __post_init__(self) -> None:
        if self.wall_time_s <= 0 or self.cpu_time_s <= 0:
            raise ValueError("sandbox time limits must be > 0")
        if self.memory_bytes <= 0 or self.max_output_bytes <= 0 or self.max_processes <= 0:
            raise ValueError("sandbox memory, output and process limits must be > 0")


class SandboxResult(BaseModel):
    """What one call did: exit status, truncated output, which limit (if any) stopped it."""

    model_config = ConfigDict(frozen=True)

    exit_code: int | None = Field(description="the program's exit code; None when killed")
    signal: str | None = Field(default=None, description="the signal that ended it, if any")
    timed_out: bool = Field(description="killed at the wall-clock limit")
    stdout: str
    stderr: str
    stdout_bytes: int = Field(description="bytes the program wrote to stdout (kept or not)")
    stderr_bytes: int
    truncated: bool = Field(description="stdout or stderr was cut to the byte cap")
    duration_s: float
    cpu_time_s: float = Field(description="CPU seconds the program (and its children) used")
    limit_hit: Literal["wall_time", "cpu_time"] | None = Field(
        default=None, description="the limit that ended it, when recognised"
    )
    isolation: Isolation


class _CappedReader(threading.Thread):
    """Drains a pipe to its end, keeping the first ``cap`` bytes and counting the rest.

    Draining (instead of stopping at the cap) keeps a chatty program from blocking on a full
    pipe until the wall-clock limit; memory stays bounded by the cap.
    """

    def __init__(self, stream: IO[bytes], cap: int) -> None:
        super().__init__(daemon=True)
        self._stream = stream
        self._cap = cap
        self.kept = bytearray()
        self.total = 0

    def run(self) -> None:
        while chunk := self._stream.read(65536):
            self.total += len(chunk)
            room = self._cap - len(self.kept)
            if room > 0:
                self.kept += chunk[:room]


def _command_prefix(isolation: Isolation) -> list[str]:
    if isolation == "namespaces":
        return [
            "unshare",
            "--net",
            "--pid",
            "--mount",
            "--mount-proc",
            "--kill-child",
            "--",
            "setpriv",
            f"--reuid={NOBODY_UID}",
            f"--regid={NOBODY_GID}",
            "--clear-groups",
            "--inh-caps=-all",
            "--",
        ]
    if isolation == "userns":
        return [
            "unshare",
            "--user",
            "--map-root-user",
            "--net",
            "--pid",
            "--mount",
            "--mount-proc",
            "--kill-child",
            "--",
        ]
    return []


def _probe(isolation: Isolation, python: str) -> bool:
    """Whether ``python`` starts under ``isolation`` here (tools present, namespaces allowed,
    and the interpreter readable by the unprivileged uid)."""
    prefix = _command_prefix(isolation)
    if prefix and (shutil.which(prefix[0]) is None or shutil.which("setpriv") is None):
        return False
    try:
        done = subprocess.run(
            [*prefix, python, "-I", "-c", "import socket"],
            cwd=tempfile.gettempdir(),
            env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")},
            capture_output=True,
            timeout=20,
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@functools.cache
def detect_isolation(python: str = sys.executable) -> Isolation:
    """The strongest isolation that works on this machine (probed once per interpreter)."""
    candidates: list[Isolation] = ["namespaces"] if os.geteuid() == 0 else ["userns"]
    for isolation in candidates:
        if _probe(isolation, python):
            return isolation
    return "python"


def _minimal_env(folder: Path) -> dict[str, str]:
    # Nothing from the parent's environment but PATH: API keys and tokens stay out.
    return {
        "PATH": "/usr/local/bin:/usr/bin:/bin",
        "HOME": str(folder),
        "TMPDIR": str(folder),
        "LANG": "C.UTF-8",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONUNBUFFERED": "1",
        # One thread each: threads count against RLIMIT_NPROC, and BLAS pools waste CPU here.
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "OPENCV_FOR_THREADS_NUM": "1",
    }


class Sandbox:
    """Runs Python source in an isolated, resource-limited subprocess (see the module docstring).

    ``files`` are copied into each call's fresh folder under the given names. ``python`` is the
    interpreter (default: this one, so numpy and OpenCV are importable). ``isolation`` overrides
    the probed level (tests use it to check the fallback).
    """

    def __init__(
        self,
        files: Mapping[str, str | Path] | None = None,
        limits: SandboxLimits | None = None,
        python: str = sys.executable,
        isolation: Isolation | None = None,
    ) -> None:
        self.files = {name: Path(path) for name, path in (files or {}).items()}
        for name in self.files:
            if Path(name).name != name or name in {"", ".", ".."}:
                raise ValueError(f"sandbox file name {name!r} must be a plain file name")
        self.limits = limits or SandboxLimits()
        self.python = python
        self.isolation: Isolation = isolation or detect_isolation(python)

    def _prepare(self, folder: Path) -> None:
        for name, source in self.files.items():
            shutil.copyfile(source, folder / name)
        if self.isolation == "namespaces":
            # The program runs as nobody: it owns its folder and files, nothing else.
            for path in [folder, *folder.iterdir()]:
                os.chown(path, NOBODY_UID, NOBODY_GID)
            folder.chmod(0o700)

    def _rlimits(self) -> list[tuple[int, int, str]]:
        """(resource, limit, prlimit option) for each limit, in one place for both ways of
        setting them."""
        limits = self.limits
        table = [
            (resource.RLIMIT_CPU, limits.cpu_time_s, "--cpu"),
            (resource.RLIMIT_AS, limits.memory_bytes, "--as"),
            (resource.RLIMIT_FSIZE, limits.max_file_bytes, "--fsize"),
            (resource.RLIMIT_CORE, 0, "--core"),
        ]
        if self.isolation != "userns":
            # In a user namespace the limit would count the caller's own processes (same uid).
            table.append((resource.RLIMIT_NPROC, limits.max_processes, "--nproc"))
        return table

    def _limit_prefix(self) -> list[str]:
        """``prlimit --cpu=N ... --``: limits set by a helper that then execs the program, so
        no Python code runs between fork and exec (``preexec_fn`` is unsafe with threads, and
        the agent loop runs tools in worker threads)."""
        return ["prlimit", *(f"{option}={value}" for _, value, option in self._rlimits()), "--"]

    def _preexec(self) -> None:
        """Fallback when ``prlimit`` is missing: the same limits between fork and exec."""
        for kind, value, _ in self._rlimits():
            resource.setrlimit(kind, (value, value))

    def run(self, code: str) -> SandboxResult:
        """Run ``code`` once in a fresh folder; never raises for anything the code does."""
        with tempfile.TemporaryDirectory(prefix="poseagent-sandbox-") as tmp:
            folder = Path(tmp)
            self._prepare(folder)
            return self._run_in(folder, code)

    def _run_in(self, folder: Path, code: str) -> SandboxResult:
        limits = self.limits
        use_prlimit = shutil.which("prlimit") is not None
        command = [
            *(self._limit_prefix() if use_prlimit else []),
            *_command_prefix(self.isolation),
            self.python,
            "-I",
            "-",
        ]
        program = (_SOCKET_PRELUDE + code).encode("utf-8")
        started = time.perf_counter()
        process = subprocess.Popen(
            command,
            cwd=folder,
            env=_minimal_env(folder),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=None if use_prlimit else self._preexec,
            start_new_session=True,  # its own process group, killed as a whole at the end
            close_fds=True,
        )
        assert process.stdin and process.stdout and process.stderr
        readers = [
            _CappedReader(process.stdout, limits.max_output_bytes),
            _CappedReader(process.stderr, limits.max_output_bytes),
        ]
        for reader in readers:
            reader.start()
        try:
            process.stdin.write(program)
            process.stdin.close()
        except BrokenPipeError:
            pass  # it died before reading its program; the exit status says why
        timed_out, status, usage = self._wait(process)
        for reader in readers:
            reader.join(timeout=5.0)
        duration = time.perf_counter() - started
        out, err = readers
        returncode = os.waitstatus_to_exitcode(status)
        exit_signal = None
        exit_code: int | None = returncode
        if returncode < 0:
            exit_signal, exit_code = signal.Signals(-returncode).name, None
        # unshare cannot re-raise the signal that killed its child (it exits 1 instead), so a
        # CPU-limit kill is recognised from the CPU time the finished process tree used.
        cpu_used = usage.ru_utime + usage.ru_stime
        limit_hit: Literal["wall_time", "cpu_time"] | None = None
        if timed_out:
            limit_hit = "wall_time"
        elif exit_code != 0 and cpu_used >= 0.8 * limits.cpu_time_s:
            # 0.8: rusage is tick-accounted and lags the kernel's limit check by a fraction.
            limit_hit = "cpu_time"
        return SandboxResult(
            exit_code=exit_code,
            signal=exit_signal,
            timed_out=timed_out,
            stdout=_decode(out.kept, out.total),
            stderr=_decode(err.kept, err.total),
            stdout_bytes=out.total,
            stderr_bytes=err.total,
            truncated=out.total > len(out.kept) or err.total > len(err.kept),
            duration_s=duration,
            cpu_time_s=cpu_used,
            limit_hit=limit_hit,
            isolation=self.isolation,
        )

    def _wait(self, process: subprocess.Popen[bytes]) -> tuple[bool, int, resource.struct_rusage]:
        """Wait up to the wall-clock limit, then kill the group; returns (timed out, wait
        status, resource usage of the finished process tree)."""
        deadline = time.monotonic() + self.limits.wall_time_s
        timed_out = False
        while True:
            # wait4, not Popen.wait: its rusage covers the children unshare waited for.
            pid, status, usage = os.wait4(process.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() >= deadline:
                timed_out = True
                _kill_group(process.pid)
                _, status, usage = os.wait4(process.pid, 0)
                break
            time.sleep(0.02)
        # Always, not only on time-out: stray children of a finished program die too (with
        # namespaces they are already gone with the PID namespace's init).
        _kill_group(process.pid)
        process.returncode = os.waitstatus_to_exitcode(status)  # reaped: Popen must not wait
        return timed_out, status, usage


def _kill_group(pgid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):  # already gone
        os.killpg(pgid, signal.SIGKILL)


def _decode(data: bytes | bytearray, total: int) -> str:
    text = bytes(data).decode("utf-8", errors="replace")
    if total > len(data):
        text += f"\n[... truncated: {total - len(data)} more bytes not shown]"
    return text


def run_python(
    code: str,
    files: Mapping[str, str | Path] | None = None,
    limits: SandboxLimits | None = None,
    isolation: Isolation | None = None,
) -> SandboxResult:
    """One-shot helper: ``Sandbox(files, limits).run(code)``."""
    return Sandbox(files, limits, isolation=isolation).run(code)


__all__: Sequence[str] = (
    "Isolation",
    "Sandbox",
    "SandboxLimits",
    "SandboxResult",
    "detect_isolation",
    "run_python",
)
