import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from poseagent.tables.builder import build_table, read_table
from poseagent.tables.journal import Journal
from tools.core.dataset import load_dataset

FAKE_JOB = textwrap.dedent(
    """
    import time
    import pyarrow as pa

    class SlowJob:
        key_columns = ("pair_id", "estimator")
        schema = pa.schema([("pair_id", pa.string()), ("estimator", pa.string()),
                            ("value", pa.float64())])
        estimators = ("a", "b")

        def __init__(self, delay):
            self.delay = delay

        def expected_keys(self, pair):
            return [(pair.pair_id, name) for name in self.estimators]

        def setup(self):
            pass

        def sort_key(self, row):
            return (row["pair_id"], row["estimator"])

        def run(self, pair):
            time.sleep(self.delay)
            return [{"pair_id": pair.pair_id, "estimator": name,
                     "value": float(len(pair.pair_id) * (i + 1))}
                    for i, name in enumerate(self.estimators)]
    """
)

RUNNER = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, sys.argv[1])
    from fake_job import SlowJob
    from poseagent.tables.builder import build_table
    from tools.core.dataset import load_dataset
    pairs = load_dataset(sys.argv[2]).pairs
    build_table(SlowJob(float(sys.argv[4])), pairs, sys.argv[3], progress=False, export_every=0)
    """
)


@pytest.fixture
def fake_job_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "jobmodule"
    folder.mkdir()
    (folder / "fake_job.py").write_text(FAKE_JOB)
    return folder


def run_build(job_dir: Path, data: Path, out: Path, delay: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", RUNNER, str(job_dir), str(data), str(out), str(delay)],
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )


def test_kill_9_then_rerun_equals_uninterrupted_build(
    tmp_path: Path, fake_job_dir: Path, sample_dir: Path
) -> None:
    reference = tmp_path / "reference.parquet"
    assert run_build(fake_job_dir, sample_dir, reference, 0.0).wait(timeout=120) == 0

    killed = tmp_path / "killed.parquet"
    journal = killed.with_suffix(".journal.jsonl")
    process = run_build(fake_job_dir, sample_dir, killed, 0.05)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if journal.exists() and journal.read_text().count("\n") >= 10:
            break
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    partial_lines = journal.read_text().count("\n")
    assert 10 <= partial_lines < 2 * 54, "the build should have been killed mid-way"
    assert not killed.exists(), "the kill came before any export"

    assert run_build(fake_job_dir, sample_dir, killed, 0.0).wait(timeout=120) == 0
    assert read_table(killed) == read_table(reference)
    assert len(read_table(killed)) == 2 * 54


def test_rerun_skips_done_pairs(tmp_path: Path, fake_job_dir: Path, sample_dir: Path) -> None:
    sys.path.insert(0, str(fake_job_dir))
    try:
        from fake_job import SlowJob  # type: ignore[import-not-found]
    finally:
        sys.path.remove(str(fake_job_dir))
    pairs = load_dataset(sample_dir).pairs[:5]
    out = tmp_path / "t.parquet"
    first = build_table(SlowJob(0.0), pairs, out, progress=False)
    assert (first.pairs_run, first.rows_written) == (5, 10)
    again = build_table(SlowJob(0.0), pairs, out, progress=False)
    assert (again.pairs_run, again.rows_written) == (0, 0)
    # a committed table without its journal still counts as done
    out.with_suffix(".journal.jsonl").unlink()
    third = build_table(SlowJob(0.0), load_dataset(sample_dir).pairs[:6], out, progress=False)
    assert (third.pairs_run, third.rows_written) == (1, 2)
    assert len(read_table(out)) == 12


def test_journal_drops_partial_last_line_and_rejects_corruption(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    rows = [{"k": str(i), "v": i} for i in range(3)]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"k": "3", "v"')
    journal = Journal(path, ("k",))
    assert len(journal) == 3
    journal.append([{"k": "3", "v": 3}, {"k": "0", "v": 99}])
    assert [r["v"] for r in Journal(path, ("k",)).rows()] == [0, 1, 2, 3]
    path.write_text('{"k": "0"}\nnot json\n{"k": "1"}\n')
    with pytest.raises(ValueError, match=r"j.jsonl:2: corrupt journal line"):
        Journal(path, ("k",))


PARALLEL_RUNNER = textwrap.dedent(
    """
    import sys
    from fake_job import SlowJob
    from poseagent.tables.builder import build_table
    from tools.core.dataset import load_dataset
    pairs = load_dataset(sys.argv[1]).pairs[:6]
    report = build_table(SlowJob(0.0), pairs, sys.argv[2], progress=False,
                         executor=sys.argv[3], workers=2, shuffle_seed=0)
    assert (report.pairs_run, report.rows_written) == (6, 12), report
    """
)


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_parallel_executors_write_the_serial_table(
    tmp_path: Path, fake_job_dir: Path, sample_dir: Path, executor: str
) -> None:
    if executor == "ray":
        pytest.importorskip("ray", reason="Ray is the optional 'ray' extra")
    sys.path.insert(0, str(fake_job_dir))
    try:
        from fake_job import SlowJob
    finally:
        sys.path.remove(str(fake_job_dir))
    serial = tmp_path / "serial.parquet"
    build_table(SlowJob(0.0), load_dataset(sample_dir).pairs[:6], serial, progress=False)

    parallel = tmp_path / f"{executor}.parquet"
    # Worker processes (spawned, or Ray's) import the job module, so it goes on their path.
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(fake_job_dir), str(root)])}
    env.pop("RAY_ADDRESS", None)
    result = subprocess.run(
        [sys.executable, "-c", PARALLEL_RUNNER, str(sample_dir), str(parallel), executor],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert read_table(parallel) == read_table(serial)
