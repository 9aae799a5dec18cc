"""ScanNet-1500 converter: SuperGlue pairs txt and LoFTR test.npz, resizing, the convention."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tools.converters.common import ConverterError
from tools.converters.scannet1500 import ScanNetOptions, convert
from tools.core.dataset import load_dataset
from tools.core.pose import scale_intrinsics

K_SMALL = np.array([[100.0, 0.0, 63.5], [0.0, 101.0, 47.5], [0.0, 0.0, 1.0]])  # for 128x96
K_LOFTR = np.array([[577.6, 0.0, 319.5], [0.0, 577.6, 239.5], [0.0, 0.0, 1.0]])  # for 640x480


def _numbers(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def write_superglue(
    scene,
    folder: Path,
    pairs: list[tuple[int, int]],
    cameras: list[np.ndarray],
    name: str = "scene0707_00",
) -> Path:
    """A SuperGlue-style ``*_pairs_with_gt.txt`` plus its 128×96 images (flat folder)."""
    lines = []
    for i, j in pairs:
        for k in (i, j):
            scene.write_image(folder / f"{name}_frame-{k:06d}.jpg", 128, 96, seed=k)
        T = scene.relative(cameras[i], cameras[j])
        lines.append(
            f"{name}_frame-{i:06d}.jpg {name}_frame-{j:06d}.jpg 0 0 "
            f"{_numbers(K_SMALL)} {_numbers(K_SMALL)} {_numbers(T)}"
        )
    path = folder / "scannet_test_pairs_with_gt.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_superglue_pairs_are_copied_resized_and_K_scaled(scene, tmp_path: Path) -> None:
    path = write_superglue(scene, tmp_path / "sg", [(0, 1), (1, 3), (0, 2)], scene.cameras)
    convert(path, tmp_path / "out", ScanNetOptions(size=(64, 48)))
    dataset = load_dataset(tmp_path / "out")
    truth = {
        f"scene0707_00_frame-{i:06d}_frame-{j:06d}": (scene.cameras[i], scene.cameras[j])
        for i, j in [(0, 1), (1, 3), (0, 2)]
    }
    scene.assert_convention(dataset, truth)
    # Sorted by pair id, numbers compared numerically.
    assert [p.pair_id for p in dataset] == sorted(truth)
    pair = dataset.pairs[0]
    np.testing.assert_allclose(pair.K0, scale_intrinsics(K_SMALL, 0.5, 0.5))
    assert cv2.imread(str(pair.image0)).shape[:2] == (48, 64)


def test_superglue_hand_made_and_folder_source(scene, tmp_path: Path) -> None:
    write_superglue(scene, tmp_path / "sg", [(0, 1)], list(scene.hand_made))
    convert(tmp_path / "sg", tmp_path / "out", ScanNetOptions(size=None))
    dataset = load_dataset(tmp_path / "out")
    scene.assert_hand_made(dataset, "scene0707_00_frame-000000_frame-000001")
    assert K_SMALL.tolist() == dataset.pairs[0].K0  # native size: K untouched


def test_superglue_malformed_lines(scene, tmp_path: Path) -> None:
    path = write_superglue(scene, tmp_path / "sg", [(0, 1), (1, 2)], scene.cameras)
    lines = path.read_text().splitlines()
    path.write_text(lines[0] + "\n" + " ".join(lines[1].split()[:37]) + "\n")
    with pytest.raises(ConverterError, match=r"pairs_with_gt\.txt:2: expected 38 columns"):
        convert(path, tmp_path / "out")
    tokens = lines[1].split()
    tokens[2] = "1"
    path.write_text(lines[0] + "\n" + " ".join(tokens) + "\n")
    with pytest.raises(ConverterError, match=r"pairs_with_gt\.txt:2: rot0/rot1"):
        convert(path, tmp_path / "out")


def write_loftr(
    scene,
    root: Path,
    pairs: list[tuple[int, int]],
    cameras: list[np.ndarray],
    with_pose_files: bool = True,
    with_intrinsics: bool = True,
) -> Path:
    """LoFTR's layout: ``test.npz`` + ``intrinsics.npz`` next to ``sceneXXXX_YY/{color,pose}``."""
    scene_dir = root / "scene0711_00"
    frames = sorted({k for pair in pairs for k in pair})
    for k in frames:
        scene.write_image(scene_dir / "color" / f"{15 * k}.jpg", 640, 480, seed=k)
        if with_pose_files:
            (scene_dir / "pose").mkdir(parents=True, exist_ok=True)
            camera_to_world = np.linalg.inv(cameras[k])
            (scene_dir / "pose" / f"{15 * k}.txt").write_text(
                "\n".join(" ".join(repr(float(v)) for v in row) for row in camera_to_world) + "\n"
            )
    names = np.array([[711, 0, 15 * i, 15 * j] for i, j in pairs], dtype=np.int64)
    rel_pose = np.stack([scene.relative(cameras[i], cameras[j])[:3].ravel() for i, j in pairs])
    np.savez(root / "test.npz", name=names, rel_pose=rel_pose)
    if with_intrinsics:
        np.savez(root / "intrinsics.npz", scene0711_00=K_LOFTR)
    return root / "test.npz"


def test_loftr_npz_with_pose_files(scene, tmp_path: Path) -> None:
    pairs = [(0, 1), (0, 3), (2, 3)]
    write_loftr(scene, tmp_path / "scannet_test_1500", pairs, scene.cameras)
    result = convert(tmp_path / "scannet_test_1500", tmp_path / "out")
    dataset = load_dataset(tmp_path / "out")
    truth = {
        f"scene0711_00_{15 * i}_{15 * j}": (scene.cameras[i], scene.cameras[j]) for i, j in pairs
    }
    scene.assert_convention(dataset, truth)
    pair = dataset.pairs[0]
    assert K_LOFTR.tolist() == pair.K0  # files are 640x480 already: K as given, bytes as given
    src = tmp_path / "scannet_test_1500" / "scene0711_00" / "color" / pair.image0.name
    assert pair.image0.read_bytes() == src.read_bytes()
    assert result.scenes == ("scene0711_00",)
    assert "pose/<frame>.txt" in (tmp_path / "out" / "SOURCE.md").read_text()


def test_loftr_hand_made(scene, tmp_path: Path) -> None:
    write_loftr(scene, tmp_path / "s", [(0, 1)], list(scene.hand_made))
    convert(tmp_path / "s" / "test.npz", tmp_path / "out")
    scene.assert_hand_made(load_dataset(tmp_path / "out"), "scene0711_00_0_15")


def test_loftr_rel_pose_and_raw_intrinsics_fallbacks(scene, tmp_path: Path) -> None:
    pairs = [(0, 1), (1, 2)]
    root = tmp_path / "s"
    write_loftr(scene, root, pairs, scene.cameras, with_pose_files=False, with_intrinsics=False)
    with pytest.raises(ConverterError, match=r"no intrinsics for scene0711_00"):
        convert(root, tmp_path / "out")
    intrinsic = root / "scene0711_00" / "intrinsic"
    intrinsic.mkdir()
    K4 = np.eye(4)
    K4[:3, :3] = K_LOFTR
    (intrinsic / "intrinsic_color.txt").write_text(
        "\n".join(" ".join(f"{v:f}" for v in row) for row in K4) + "\n"
    )
    convert(root, tmp_path / "out", ScanNetOptions(size=(320, 240)))
    dataset = load_dataset(tmp_path / "out")
    scene.assert_convention(
        dataset,
        {f"scene0711_00_{15 * i}_{15 * j}": (scene.cameras[i], scene.cameras[j]) for i, j in pairs},
    )
    np.testing.assert_allclose(dataset.pairs[0].K0, scale_intrinsics(K_LOFTR, 0.5, 0.5))
    assert "'rel_pose'" in (tmp_path / "out" / "SOURCE.md").read_text()


def test_loftr_errors(scene, tmp_path: Path) -> None:
    root = tmp_path / "s"
    write_loftr(scene, root, [(0, 1)], scene.cameras)
    np.savez(root / "test.npz", name=np.array([[711, 0, 0, 15]]))  # no rel_pose
    (root / "scene0711_00" / "pose" / "15.txt").write_text("1 0 0\n")
    with pytest.raises(ConverterError, match=r"15\.txt: expected a 4x4"):
        convert(root, tmp_path / "out")
    (root / "scene0711_00" / "pose" / "15.txt").write_text(
        "-inf -inf -inf -inf\n" * 3 + "0 0 0 1\n"
    )  # ScanNet's mark of a lost frame
    with pytest.raises(ConverterError, match=r"15\.txt: camera-to-world pose: has non-finite"):
        convert(root, tmp_path / "out")
    np.savez(root / "test.npz", pairs=np.zeros((1, 4)))
    with pytest.raises(ConverterError, match=r"test\.npz: no 'name' array \(keys: \['pairs'\]\)"):
        convert(root, tmp_path / "out")
