"""Run a per-pair job over a data set into a keyed table: resumable, idempotent, parallel.

The journal (JSONL, fsynced per pair) is the crash-safe log; the Parquet file is the table that
is committed and read downstream, rewritten from the journal at the end of a build (and every
``export_every`` pairs, so a long build that is stopped still leaves a usable table).
A killed build loses at most the pairs in flight; re-running skips every key already present.
"""

from __future__ import annotations

import multiprocessing
import os
import random
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from poseagent.tables.journal import Journal, Key, Row
from tools.core.pair import ImagePair


class PairJob(Protocol):
    """Work done once per pair, producing rows keyed by ``key_columns``.

    Jobs are pickled to worker processes, so they hold configuration only; ``setup`` loads
    models once per process. ``run`` never raises for a bad pair: it returns failure rows.
    """

    key_columns: tuple[str, ...]
    schema: pa.Schema

    def expected_keys(self, pair: ImagePair) -> list[Key]: ...

    def setup(self) -> None: ...

    def run(self, pair: ImagePair) -> list[Row]: ...

    def sort_key(self, row: Row) -> tuple[Any, ...]: ...


@dataclass(frozen=True)
class BuildReport:
    table_path: Path
    pairs_total: int
    pairs_run: int
    rows_written: int
    seconds: float


def configure_threads(threads: int) -> None:
    """Pin intra-op threads so ``workers × threads`` never oversubscribes the machine's cores."""
    import cv2
    import torch

    torch.set_num_threads(max(1, threads))
    cv2.setNumThreads(max(1, threads))
    os.environ["OMP_NUM_THREADS"] = str(max(1, threads))


_WORKER_JOB: PairJob | None = None


def _worker_init(job: PairJob, threads: int) -> None:
    global _WORKER_JOB
    configure_threads(threads)
    job.setup()
    _WORKER_JOB = job


def _worker_run(pair: ImagePair) -> list[Row]:
    assert _WORKER_JOB is not None, "worker used before initialisation"
    return _WORKER_JOB.run(pair)


def read_table(path: str | Path) -> list[Row]:
    return pq.read_table(path).to_pylist()


def write_table(
    rows: Iterable[Row], schema: pa.Schema, path: Path, sort_key: Callable[[Row], tuple[Any, ...]]
) -> None:
    ordered = sorted(rows, key=sort_key)
    columns = {name: [row.get(name) for row in ordered] for name in schema.names}
    table = pa.Table.from_pydict(columns, schema=schema)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp, compression="zstd")
    tmp.replace(path)


def _run_local(job: PairJob, pairs: Sequence[ImagePair], workers: int) -> Iterator[list[Row]]:
    cores = os.cpu_count() or 1
    threads = max(1, cores // max(1, workers))
    if workers <= 1:
        _worker_init(job, threads)
        for pair in pairs:
            yield _worker_run(pair)
        return
    # spawn, not fork: a forked child inherits torch's OpenMP state and can deadlock.
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers, initializer=_worker_init, initargs=(job, threads)) as pool:
        yield from pool.imap_unordered(_worker_run, pairs, chunksize=1)


def _run_ray(job: PairJob, pairs: Sequence[ImagePair], workers: int) -> Iterator[list[Row]]:
    try:
        import ray
    except ImportError as e:
        raise RuntimeError("--executor ray needs Ray: pip install 'poseagent[ray]'") from e
    if not ray.is_initialized():
        if os.environ.get("RAY_ADDRESS"):
            # A running cluster (``ray start``): join it; its nodes bring their own CPUs.
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)

    # One CPU per actor, so Ray places at most one worker per core on every node.
    @ray.remote(num_cpus=1)
    class JobActor:
        def __init__(self, job: PairJob) -> None:
            _worker_init(job, threads=1)

        def run(self, pair: ImagePair) -> list[Row]:
            return _worker_run(pair)

    actors = [JobActor.remote(job) for _ in range(max(1, workers))]  # type: ignore[attr-defined]
    pending: dict[Any, int] = {}
    queue = list(pairs)
    for index, actor in enumerate(actors):
        if queue:
            pending[actor.run.remote(queue.pop(0))] = index
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        ref = done[0]
        actor_index = pending.pop(ref)
        yield ray.get(ref)
        if queue:
            pending[actors[actor_index].run.remote(queue.pop(0))] = actor_index


EXECUTORS = {"local": _run_local, "ray": _run_ray}


def build_table(
    job: PairJob,
    pairs: Sequence[ImagePair],
    table_path: str | Path,
    *,
    journal_path: str | Path | None = None,
    workers: int = 1,
    executor: str = "local",
    export_every: int = 25,
    progress: bool = True,
    limit: int | None = None,
    shuffle_seed: int | None = None,
) -> BuildReport:
    """Run ``job`` on every pair whose keys are not all present yet; write the Parquet table.

    Rows already in an existing table at ``table_path`` count as done, so a committed table can be
    extended without its journal. ``shuffle_seed`` runs pairs in a seeded random order, so a
    build stopped early (or capped by ``limit``) leaves a uniform sample of the set, not a prefix.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor '{executor}' (known: {', '.join(EXECUTORS)})")
    table_path = Path(table_path)
    journal = Journal(journal_path or table_path.with_suffix(".journal.jsonl"), job.key_columns)
    if table_path.exists():
        journal.seed(read_table(table_path))
    todo = [p for p in pairs if not all(k in journal for k in job.expected_keys(p))]
    if shuffle_seed is not None:
        order = random.Random(shuffle_seed).sample(range(len(todo)), len(todo))
        todo = [todo[i] for i in order]
    if limit is not None:
        todo = todo[:limit]
    start = time.perf_counter()
    written = 0
    run = EXECUTORS[executor]
    bar = tqdm(total=len(todo), disable=not progress, unit="pair", dynamic_ncols=True)
    try:
        for done_count, rows in enumerate(run(job, todo, workers), start=1):
            written += journal.append(rows)
            bar.update(1)
            if export_every and done_count % export_every == 0:
                write_table(journal.rows(), job.schema, table_path, job.sort_key)
    finally:
        bar.close()
        if len(journal):
            write_table(journal.rows(), job.schema, table_path, job.sort_key)
    return BuildReport(table_path, len(pairs), len(todo), written, time.perf_counter() - start)
