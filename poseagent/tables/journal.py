"""An append-only JSONL journal: the crash-safe write-ahead log behind every table build.

Each finished unit of work is one line, flushed (and fsynced) before the next starts, so a process
killed at any moment leaves every completed line intact and at most one partial last line, which
the reader drops. Rows are keyed; a key written twice keeps its first row, which makes re-runs
idempotent.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

Row = dict[str, Any]
Key = tuple[str, ...]


class Journal:
    """Rows keyed by ``key_columns``, persisted as JSONL at ``path``."""

    def __init__(self, path: str | Path, key_columns: tuple[str, ...]) -> None:
        self.path = Path(path)
        self.key_columns = key_columns
        self._rows: dict[Key, Row] = {}
        self._load()

    def key(self, row: Row) -> Key:
        return tuple(str(row[column]) for column in self.key_columns)

    def _load(self) -> None:
        if not self.path.exists():
            return
        raw = self.path.read_bytes()
        lines = raw.split(b"\n")
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                if number == len(lines):
                    break  # the partial last line of a killed writer
                raise ValueError(f"{self.path}:{number}: corrupt journal line") from None
            self._rows.setdefault(self.key(row), row)
        if raw and not raw.endswith(b"\n"):
            # Cut the partial tail so the next append starts on a fresh line.
            keep = raw.rfind(b"\n") + 1
            with self.path.open("r+b") as handle:
                handle.truncate(keep)

    def __contains__(self, key: Key) -> bool:
        return key in self._rows

    def __len__(self) -> int:
        return len(self._rows)

    def rows(self) -> Iterator[Row]:
        return iter(self._rows.values())

    def seed(self, rows: Iterable[Row]) -> None:
        """Mark rows (e.g. from a committed table) as done without rewriting them."""
        for row in rows:
            self._rows.setdefault(self.key(row), row)

    def append(self, rows: Iterable[Row]) -> int:
        """Persist new rows (already-present keys are skipped); returns how many were written."""
        fresh = [row for row in rows if self.key(row) not in self._rows]
        if not fresh:
            return 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        payload = "".join(json.dumps(row, allow_nan=True) + "\n" for row in fresh)
        with self.path.open("a", encoding="utf-8") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        for row in fresh:
            self._rows[self.key(row)] = row
        return len(fresh)
