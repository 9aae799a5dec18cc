"""What every converter shares: output folder safety, determinism, hard links, the cap."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tools.converters import registry
from tools.converters.common import CommonOptions, ConverterError, frame_pairs, natural_key
from tools.converters.kitti import KittiOptions, convert
from tools.core.dataset import load_dataset

ALL_PAIRS = KittiOptions(gaps=(1, 2, 3), stride=1)  # 6 pairs over the 4 synthetic cameras


@pytest.fixture
def kitti_root(scene, tmp_path: Path) -> Path:
    return scene.write_kitti(tmp_path / "dataset", "00", scene.cameras)


def test_output_is_deterministic(kitti_root: Path, tmp_path: Path) -> None:
    convert(kitti_root, tmp_path / "a" / "out", ALL_PAIRS)
    convert(kitti_root, tmp_path / "b" / "out", ALL_PAIRS)
    for name in ("pairs.jsonl", "SOURCE.md"):
        assert (tmp_path / "a" / "out" / name).read_bytes() == (
            tmp_path / "b" / "out" / name
        ).read_bytes()


def test_existing_output_is_protected(kitti_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    convert(kitti_root, out, ALL_PAIRS)
    with pytest.raises(ConverterError, match=r"not empty.*--overwrite"):
        convert(kitti_root, out, ALL_PAIRS)
    result = convert(
        kitti_root, out, KittiOptions(gaps=(1,), stride=1), CommonOptions(overwrite=True)
    )
    assert result.pairs == len(load_dataset(out)) == 3
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ConverterError, match="refusing to overwrite"):
        convert(kitti_root, out, ALL_PAIRS, CommonOptions(overwrite=True))
    assert (out / "notes.txt").read_text() == "mine"


def test_hardlink_mode_links_unchanged_images(kitti_root: Path, tmp_path: Path) -> None:
    convert(kitti_root, tmp_path / "out", ALL_PAIRS, CommonOptions(image_mode="hardlink"))
    pair = load_dataset(tmp_path / "out").pairs[0]
    source = kitti_root / "sequences" / "00" / "image_0" / pair.image0.name
    assert os.path.samefile(pair.image0, source)


def test_max_pairs_is_a_seeded_sorted_sample(kitti_root: Path, tmp_path: Path) -> None:
    ids = []
    for run in ("a", "b"):
        convert(kitti_root, tmp_path / run, ALL_PAIRS, CommonOptions(max_pairs=4, seed=3))
        ids.append([p.pair_id for p in load_dataset(tmp_path / run)])
    assert ids[0] == ids[1] == sorted(ids[0], key=natural_key) and len(ids[0]) == 4
    # Only the images the kept pairs use are stored.
    stored = {p.name for p in (tmp_path / "a" / "images").rglob("*.png")}
    used = {q.name for p in load_dataset(tmp_path / "a") for q in (p.image0, p.image1)}
    assert stored == used


def test_empty_selection_and_bad_range(kitti_root: Path, tmp_path: Path) -> None:
    with pytest.raises(ConverterError, match="no pairs to write: 6 candidate pairs"):
        convert(kitti_root, tmp_path / "out", ALL_PAIRS, CommonOptions(min_rotation=170.0))
    with pytest.raises(ConverterError, match="rotation range"):
        convert(
            kitti_root,
            tmp_path / "out",
            ALL_PAIRS,
            CommonOptions(min_rotation=20.0, max_rotation=10.0),
        )
    assert not (tmp_path / "out").exists()


def test_helpers_and_registry() -> None:
    assert frame_pairs(5, (1, 3), 2) == [(0, 1), (0, 3), (2, 3)]
    assert sorted(["f10", "f9", "f100"], key=natural_key) == ["f9", "f10", "f100"]
    assert registry.format_names() == ["tum", "kitti", "scannet1500", "megadepth1500", "colmap"]
    with pytest.raises(ConverterError, match="unknown data-set format 'nope'; known: tum"):
        registry.get_format("nope")
