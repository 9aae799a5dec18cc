"""Reading and writing ``pairs.jsonl`` data-set folders (format in DESIGN.md).

A folder holds ``images/`` and ``pairs.jsonl``, one JSON object a line::

    {"pair_id", "scene", "image0", "image1", "K0", "K1", "T_0to1", "source"}

Image paths are relative to the folder; ``T_0to1`` is the 4×4 ``cam1_from_cam0`` (optional: a
pair without ground truth can still be run, just not scored).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from tools.core.pair import ImagePair
from tools.core.pose import RelativePose, is_rotation

PAIRS_FILE = "pairs.jsonl"
REQUIRED_FIELDS = ("pair_id", "image0", "image1", "K0", "K1")


class DatasetFormatError(ValueError):
    """A ``pairs.jsonl`` line is malformed. The message names the file, the line and the field."""


@dataclass(frozen=True)
class RejectedRecord:
    """A ``pairs.jsonl`` line left out by ``load_dataset(..., skip_invalid=True)``: its line
    number, its ``pair_id`` when it has a readable one, and the error naming the problem."""

    line: int
    pair_id: str | None
    message: str


@dataclass(frozen=True)
class Dataset:
    """A loaded data set: its name (the folder name), root folder and pairs in file order;
    ``rejected`` lists the lines left out when loading with ``skip_invalid``."""

    name: str
    root: Path
    pairs: tuple[ImagePair, ...]
    rejected: tuple[RejectedRecord, ...] = ()

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self) -> Iterator[ImagePair]:
        return iter(self.pairs)

    @property
    def scenes(self) -> list[str]:
        return sorted({pair.scene for pair in self.pairs})

    def subset(self, pair_ids: Iterable[str]) -> Dataset:
        wanted = set(pair_ids)
        return Dataset(self.name, self.root, tuple(p for p in self.pairs if p.pair_id in wanted))


def _matrix(value: Any, shape: tuple[int, int], where: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise DatasetFormatError(f"{where}: not a numeric matrix ({e})") from e
    if array.shape != shape:
        raise DatasetFormatError(
            f"{where}: expected a {shape[0]}x{shape[1]} matrix, got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise DatasetFormatError(f"{where}: has non-finite entries")
    return array


def parse_pair(
    record: dict[str, Any], root: Path, where: str, check_files: bool = True
) -> ImagePair:
    """Validate one ``pairs.jsonl`` record and build an :class:`ImagePair`."""
    if not isinstance(record, dict):
        raise DatasetFormatError(f"{where}: expected a JSON object, got {type(record).__name__}")
    for field in REQUIRED_FIELDS:
        if field not in record:
            raise DatasetFormatError(f"{where}: missing field '{field}'")
    for field in ("K0", "K1"):
        K = _matrix(record[field], (3, 3), f"{where}: field '{field}'")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise DatasetFormatError(
                f"{where}: field '{field}': focal length must be > 0, got fx={K[0, 0]}, "
                f"fy={K[1, 1]}"
            )
        if not np.allclose(K[2], [0, 0, 1]):
            raise DatasetFormatError(f"{where}: field '{field}': last row must be [0, 0, 1]")
    truth = None
    if record.get("T_0to1") is not None:
        T = _matrix(record["T_0to1"], (4, 4), f"{where}: field 'T_0to1'")
        if not is_rotation(T[:3, :3], tol=1e-3) or not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
            raise DatasetFormatError(
                f"{where}: field 'T_0to1': not a rigid transform (rotation block not orthonormal "
                "with det +1, or last row not [0, 0, 0, 1])"
            )
        truth = RelativePose.from_matrix(T)
    images = {}
    for field in ("image0", "image1"):
        if not isinstance(record[field], str) or not record[field]:
            raise DatasetFormatError(f"{where}: field '{field}': expected a relative path string")
        path = (root / record[field]).resolve()
        if check_files and not path.is_file():
            raise DatasetFormatError(f"{where}: field '{field}': image file not found: {path}")
        images[field] = path
    try:
        return ImagePair(
            pair_id=str(record["pair_id"]),
            scene=str(record.get("scene", "unknown")),
            image0=images["image0"],
            image1=images["image1"],
            K0=record["K0"],
            K1=record["K1"],
            cam1_from_cam0=truth,
            source=str(record.get("source", "")),
        )
    except ValidationError as e:
        raise DatasetFormatError(f"{where}: {e.errors()[0]['msg']}") from e


def load_dataset(
    folder: str | Path, check_files: bool = True, skip_invalid: bool = False
) -> Dataset:
    """Load a data-set folder; every problem raises :class:`DatasetFormatError` naming the line.

    ``skip_invalid``: a malformed line is left out and listed in ``Dataset.rejected`` instead
    (a batch run reports it as a failed pair and goes on); a missing ``pairs.jsonl`` still
    raises, and so does a file with neither a valid nor a rejected line.
    """
    root = Path(folder).resolve()
    pairs_path = root / PAIRS_FILE
    if not pairs_path.is_file():
        raise DatasetFormatError(f"{root}: no {PAIRS_FILE} in this folder")
    pairs: list[ImagePair] = []
    rejected: list[RejectedRecord] = []
    seen: set[str] = set()
    with pairs_path.open(encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            where = f"{pairs_path}:{number}"
            record: Any = None
            try:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError as e:
                    raise DatasetFormatError(f"{where}: invalid JSON ({e.msg})") from e
                pair = parse_pair(record, root, where, check_files=check_files)
                if pair.pair_id in seen:
                    raise DatasetFormatError(f"{where}: duplicate pair_id '{pair.pair_id}'")
            except DatasetFormatError as e:
                if not skip_invalid:
                    raise
                pair_id = record.get("pair_id") if isinstance(record, dict) else None
                rejected.append(
                    RejectedRecord(number, None if pair_id is None else str(pair_id), str(e))
                )
                continue
            seen.add(pair.pair_id)
            pairs.append(pair)
    if not pairs and not rejected:
        raise DatasetFormatError(f"{pairs_path}: no pairs")
    return Dataset(root.name, root, tuple(pairs), tuple(rejected))


def pair_record(pair: ImagePair, root: Path) -> dict[str, Any]:
    """The ``pairs.jsonl`` record of a pair, with image paths relative to ``root``."""
    record: dict[str, Any] = {
        "pair_id": pair.pair_id,
        "scene": pair.scene,
        "image0": Path(pair.image0).resolve().relative_to(root.resolve()).as_posix(),
        "image1": Path(pair.image1).resolve().relative_to(root.resolve()).as_posix(),
        "K0": pair.K0,
        "K1": pair.K1,
        "T_0to1": None if pair.cam1_from_cam0 is None else pair.cam1_from_cam0.matrix().tolist(),
        "source": pair.source,
    }
    return record


def write_pairs(pairs: Sequence[ImagePair], root: str | Path) -> Path:
    """Write ``pairs.jsonl`` into ``root`` (images must already lie under it)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / PAIRS_FILE
    tmp = path.with_suffix(".jsonl.tmp")
    with tmp.open("w", encoding="utf-8") as handle:
        for pair in pairs:
            handle.write(json.dumps(pair_record(pair, root)) + "\n")
    tmp.replace(path)
    return path


SPLITS = ("train", "val", "test")


def scene_split(
    scene_keys: Iterable[str],
    fractions: tuple[float, float, float] = (0.6, 0.2, 0.2),
    seed: int = 0,
) -> dict[str, str]:
    """Assign each scene key to train/val/test, deterministically, so splits are scene-disjoint.

    Scenes are ordered by a seeded hash and cut by the cumulative fractions; with fewer scenes
    than splits, later splits stay empty rather than sharing a scene.
    """
    if len(fractions) != 3 or any(f < 0 for f in fractions) or abs(sum(fractions) - 1) > 1e-9:
        raise ValueError(
            f"fractions must be three non-negative numbers summing to 1, got {fractions}"
        )
    keys = sorted(set(scene_keys))

    def order(key: str) -> str:
        return hashlib.sha256(f"{seed}:{key}".encode()).hexdigest()

    keys.sort(key=order)
    # A scene's position is its centre (index + 0.5) on the [0, n] line cut at the cumulative
    # fractions; the centre keeps rounding symmetric, so 20 scenes at 0.6/0.2/0.2 give 12/4/4.
    bounds = np.cumsum(fractions)[:-1] * len(keys)
    return {
        key: SPLITS[int(np.searchsorted(bounds, index + 0.5, side="right"))]
        for index, key in enumerate(keys)
    }
