import json
from pathlib import Path

import numpy as np
import pytest

from tools.core.dataset import (
    DatasetFormatError,
    load_dataset,
    scene_split,
    write_pairs,
)

K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
T = np.eye(4).tolist()


def make_set(tmp_path: Path, records: list[dict]) -> Path:
    (tmp_path / "images").mkdir(exist_ok=True)
    for name in ("a.png", "b.png"):
        (tmp_path / "images" / name).write_bytes(b"not decoded by the loader")
    with (tmp_path / "pairs.jsonl").open("w") as handle:
        for record in records:
            handle.write(json.dumps(record) + "\n")
    return tmp_path


def record(**changes: object) -> dict:
    base = {
        "pair_id": "p0",
        "scene": "s",
        "image0": "images/a.png",
        "image1": "images/b.png",
        "K0": K,
        "K1": K,
        "T_0to1": T,
        "source": "test",
    }
    base.update(changes)
    return base


def test_loads_the_bundled_sample(sample_dir: Path) -> None:
    dataset = load_dataset(sample_dir)
    assert len(dataset) == 54
    assert all(pair.has_ground_truth for pair in dataset)
    assert dataset.scenes == ["freiburg3_long_office_household"]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"image0": "images/missing.png"}, "line 1.*'image0'.*not found"),
        ({"K0": [[1, 0], [0, 1]]}, "line 1.*'K0'.*3x3"),
        ({"K1": [[0.0, 0, 1], [0, 500, 1], [0, 0, 1]]}, "line 1.*'K1'.*focal"),
        ({"K0": [[float("nan"), 0, 1], [0, 5, 1], [0, 0, 1]]}, "'K0'.*non-finite"),
        ({"T_0to1": (np.eye(4) * 2).tolist()}, "'T_0to1'.*rigid"),
        ({"T_0to1": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}, "'T_0to1'.*4x4"),
    ],
)
def test_bad_lines_name_line_and_field(tmp_path: Path, changes: dict, message: str) -> None:
    folder = make_set(tmp_path, [record(**changes)])
    with pytest.raises(DatasetFormatError, match=message.replace("line 1", "pairs.jsonl:1")):
        load_dataset(folder)


def test_missing_field_and_bad_json(tmp_path: Path) -> None:
    bad = record()
    del bad["K1"]
    with pytest.raises(DatasetFormatError, match=r"pairs\.jsonl:1: missing field 'K1'"):
        load_dataset(make_set(tmp_path, [bad]))
    (tmp_path / "pairs.jsonl").write_text(json.dumps(record()) + "\n{not json\n")
    with pytest.raises(DatasetFormatError, match=r"pairs\.jsonl:2: invalid JSON"):
        load_dataset(tmp_path)


def test_duplicate_ids_rejected(tmp_path: Path) -> None:
    with pytest.raises(DatasetFormatError, match="duplicate pair_id 'p0'"):
        load_dataset(make_set(tmp_path, [record(), record()]))


def test_pairs_without_ground_truth_load(tmp_path: Path) -> None:
    dataset = load_dataset(make_set(tmp_path, [record(T_0to1=None)]))
    assert not dataset.pairs[0].has_ground_truth


def test_write_then_load_round_trips(tmp_path: Path) -> None:
    dataset = load_dataset(make_set(tmp_path, [record(), record(pair_id="p1")]))
    write_pairs(dataset.pairs, tmp_path)
    again = load_dataset(tmp_path)
    assert again.pairs == dataset.pairs


def test_scene_split_is_disjoint_deterministic_and_covers_all() -> None:
    scenes = [f"scene{i}" for i in range(20)]
    split = scene_split(scenes, (0.6, 0.2, 0.2), seed=3)
    assert split == scene_split(list(reversed(scenes)), (0.6, 0.2, 0.2), seed=3)
    assert set(split) == set(scenes)
    counts = {name: list(split.values()).count(name) for name in ("train", "val", "test")}
    assert counts == {"train": 12, "val": 4, "test": 4}
    assert scene_split(scenes, seed=4) != split
    with pytest.raises(ValueError, match="fractions"):
        scene_split(scenes, (0.5, 0.5, 0.5))


def test_skip_invalid_keeps_good_lines_and_lists_the_rejected(tmp_path: Path) -> None:
    records = [
        record(),
        record(pair_id="bad_k", K0=[[0.0, 0, 1], [0, 5, 1], [0, 0, 1]]),
        record(),  # duplicate id
        record(pair_id="p1"),
    ]
    folder = make_set(tmp_path, records)
    with (folder / "pairs.jsonl").open("a") as handle:
        handle.write("{not json\n")
    dataset = load_dataset(folder, skip_invalid=True)
    assert [p.pair_id for p in dataset.pairs] == ["p0", "p1"]
    assert [(r.line, r.pair_id) for r in dataset.rejected] == [(2, "bad_k"), (3, "p0"), (5, None)]
    assert "focal" in dataset.rejected[0].message
    assert "duplicate pair_id" in dataset.rejected[1].message
    assert "invalid JSON" in dataset.rejected[2].message
    # the strict default still stops at the first bad line
    with pytest.raises(DatasetFormatError, match=r"pairs\.jsonl:2"):
        load_dataset(folder)
