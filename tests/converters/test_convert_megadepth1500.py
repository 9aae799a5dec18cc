"""MegaDepth-1500 converter: LoFTR scene-info npz (object arrays), dedup, resizing, convention."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tools.converters.common import ConverterError
from tools.converters.megadepth1500 import MegaDepthOptions, convert
from tools.core.dataset import load_dataset
from tools.core.pose import scale_intrinsics

K = np.array([[90.0, 0.0, 39.5], [0.0, 90.0, 29.5], [0.0, 0.0, 1.0]])  # for the 80x60 files


def _objects(values: list) -> np.ndarray:
    array = np.empty(len(values), dtype=object)
    for index, value in enumerate(values):
        array[index] = value  # element-wise, so numpy does not fuse the matrices into one array
    return array


def write_scene_info(
    scene,
    root: Path,
    file_name: str,
    cameras: list[np.ndarray],
    pairs: list[tuple[int, int]],
    missing: int | None = None,
) -> Path:
    """A scene-info npz like LoFTR's: paths, K and world→camera poses per image, pair_infos."""
    paths = []
    for k in range(len(cameras)):
        relative = f"Undistorted_SfM/0015/images/{1000 + k}_abc_o.jpg"
        scene.write_image(root / relative, 80, 60, seed=k)
        paths.append(relative)
    intrinsics = [K.copy() for _ in cameras]
    poses = [T.copy() for T in cameras]
    if missing is not None:
        paths[missing] = intrinsics[missing] = poses[missing] = None
    pair_infos = _objects([((i, j), 0.3, np.zeros((0, 2))) for i, j in pairs])
    info_dir = root / "megadepth_test_1500_scene_info"
    info_dir.mkdir(parents=True, exist_ok=True)
    path = info_dir / file_name
    np.savez(
        path,
        image_paths=_objects(paths),
        depth_paths=_objects([None] * len(paths)),
        intrinsics=_objects(intrinsics),
        poses=_objects(poses),
        pair_infos=pair_infos,
    )
    return info_dir


def test_scene_info_pairs_follow_the_convention(scene, tmp_path: Path) -> None:
    info_dir = write_scene_info(
        scene, tmp_path, "0015_0.1_0.3.npz", scene.cameras, [(0, 1), (0, 2), (1, 3)]
    )
    # A second overlap bin of the same scene that repeats one pair (0, 2): listed once.
    write_scene_info(scene, tmp_path, "0015_0.3_0.5.npz", scene.cameras, [(2, 3), (0, 2)])
    result = convert(info_dir, tmp_path / "out")
    dataset = load_dataset(tmp_path / "out")
    truth = {
        f"0015_{1000 + i}_abc_o_{1000 + j}_abc_o": (scene.cameras[i], scene.cameras[j])
        for i, j in [(0, 1), (0, 2), (1, 3), (2, 3)]
    }
    scene.assert_convention(dataset, truth)
    assert result.candidates == 4 and result.scenes == ("0015",)
    assert K.tolist() == dataset.pairs[0].K0
    # T_0to1 = T_c1_w @ inv(T_c0_w), LoFTR's T1 @ inv(T0), with world-to-camera poses.
    np.testing.assert_allclose(
        dataset.pairs[0].cam1_from_cam0.matrix(),
        scene.cameras[1] @ np.linalg.inv(scene.cameras[0]),
        atol=1e-12,
    )


def test_hand_made_translation_along_x(scene, tmp_path: Path) -> None:
    info_dir = write_scene_info(
        scene, tmp_path, "0022_0.1_0.3.npz", list(scene.hand_made), [(0, 1)]
    )
    convert(info_dir / "0022_0.1_0.3.npz", tmp_path / "out")
    scene.assert_hand_made(load_dataset(tmp_path / "out"), "0022_1000_abc_o_1001_abc_o")


def test_long_side_shrinks_images_and_scales_K(scene, tmp_path: Path) -> None:
    info_dir = write_scene_info(scene, tmp_path, "0015_0.1_0.3.npz", scene.cameras, [(0, 1)])
    convert(info_dir, tmp_path / "out", MegaDepthOptions(long_side=40))
    pair = load_dataset(tmp_path / "out").pairs[0]
    assert cv2.imread(str(pair.image0)).shape[:2] == (30, 40)
    np.testing.assert_allclose(pair.K0, scale_intrinsics(K, 0.5, 0.5))


def test_errors_name_the_file(scene, tmp_path: Path) -> None:
    info_dir = write_scene_info(
        scene, tmp_path, "0015_0.1_0.3.npz", scene.cameras, [(0, 3)], missing=3
    )
    with pytest.raises(ConverterError, match=r"0015_0\.1_0\.3\.npz: pair_infos\[0\]: image 3"):
        convert(info_dir, tmp_path / "out")
    np.savez(info_dir / "0015_0.1_0.3.npz", image_paths=_objects(["a.jpg"]))
    with pytest.raises(ConverterError, match=r"missing arrays \['intrinsics', 'poses', "):
        convert(info_dir, tmp_path / "out")
    (info_dir / "0015_0.1_0.3.npz").write_bytes(b"\x80\x04not a zip")  # a pickle, not an npz
    with pytest.raises(ConverterError, match=r"not an \.npz file"):
        convert(info_dir, tmp_path / "out")


def test_images_elsewhere_need_images_option(scene, tmp_path: Path) -> None:
    info_dir = write_scene_info(
        scene, tmp_path / "data", "0015_0.1_0.3.npz", scene.cameras, [(0, 1)]
    )
    moved = tmp_path / "info"
    info_dir.rename(moved)
    with pytest.raises(ConverterError, match="pass --images"):
        convert(moved, tmp_path / "out")
    convert(moved, tmp_path / "out", MegaDepthOptions(images=tmp_path / "data"))
    assert len(load_dataset(tmp_path / "out")) == 1
