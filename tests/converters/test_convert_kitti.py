"""KITTI odometry converter: poses/NN.txt (cam0→world), calib.txt P0..P3, the convention."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tools.converters.common import ConverterError
from tools.converters.kitti import KittiOptions, convert
from tools.core.dataset import load_dataset


def write_kitti(scene, root: Path, sequence: str, cam_from_world: list[np.ndarray]) -> Path:
    return scene.write_kitti(root, sequence, cam_from_world)


def test_relative_poses_follow_cam1_from_cam0(scene, tmp_path: Path) -> None:
    root = write_kitti(scene, tmp_path / "dataset", "00", scene.cameras)
    result = convert(root, tmp_path / "out", KittiOptions(gaps=(1, 2), stride=1))
    dataset = load_dataset(tmp_path / "out")
    truth = {
        f"kitti_00_{i:06d}_{j:06d}": (scene.cameras[i], scene.cameras[j])
        for i in range(4)
        for j in range(i + 1, min(i + 3, 4))
    }
    assert result.pairs == 5
    scene.assert_convention(dataset, truth)
    assert scene.kitti_K.tolist() == dataset.pairs[0].K0
    assert dataset.pairs[0].image0.parent.name == "image_0"


def test_hand_made_translation_along_x(scene, tmp_path: Path) -> None:
    root = write_kitti(scene, tmp_path / "dataset", "03", list(scene.hand_made))
    convert(root / "sequences" / "03", tmp_path / "out", KittiOptions(gaps=(1,), stride=1))
    dataset = load_dataset(tmp_path / "out")
    scene.assert_hand_made(dataset, "kitti_03_000000_000001")
    # The raw poses line of frame 1 is camera-to-world: its translation is the centre (+1, 0, 0).
    assert (root / "poses" / "03.txt").read_text().splitlines()[1].split()[3] == "1.0"


def test_right_camera_is_conjugated_by_the_stereo_offset(scene, tmp_path: Path) -> None:
    root = write_kitti(scene, tmp_path / "dataset", "00", scene.cameras)
    convert(root, tmp_path / "out", KittiOptions(camera=1, gaps=(1,), stride=1))
    dataset = load_dataset(tmp_path / "out")
    cam1_from_cam0 = np.eye(4)
    cam1_from_cam0[0, 3] = -scene.kitti_baseline
    truth = {
        f"kitti_00_cam1_{i:06d}_{i + 1:06d}": (
            cam1_from_cam0 @ scene.cameras[i],
            cam1_from_cam0 @ scene.cameras[i + 1],
        )
        for i in range(3)
    }
    scene.assert_convention(dataset, truth)
    assert dataset.pairs[0].image0.parent.name == "image_1"


def test_sequences_without_poses_are_skipped_and_named_ones_required(scene, tmp_path: Path) -> None:
    root = write_kitti(scene, tmp_path / "dataset", "00", scene.cameras)
    (root / "sequences" / "11" / "image_0").mkdir(parents=True)  # test sequence: no poses
    result = convert(root, tmp_path / "out", KittiOptions(gaps=(1,), stride=1))
    assert result.scenes == ("kitti_00",)
    with pytest.raises(ConverterError, match=r"poses file not found: .*11\.txt"):
        convert(root, tmp_path / "out2", KittiOptions(sequences=("11",)))


def test_malformed_pose_line_names_file_and_line(scene, tmp_path: Path) -> None:
    root = write_kitti(scene, tmp_path / "dataset", "00", scene.cameras)
    poses = root / "poses" / "00.txt"
    lines = poses.read_text().splitlines()
    lines[1] = " ".join(lines[1].split()[:11])
    poses.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConverterError, match=r"00\.txt:2: expected 12 values"):
        convert(root, tmp_path / "out")
    lines[1] = " ".join(["2"] * 12)  # not a rotation
    poses.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConverterError, match=r"00\.txt:2: pose: rotation block"):
        convert(root, tmp_path / "out")


def test_missing_projection_matrix(scene, tmp_path: Path) -> None:
    root = write_kitti(scene, tmp_path / "dataset", "00", scene.cameras)
    calib = root / "sequences" / "00" / "calib.txt"
    calib.write_text(
        "".join(line + "\n" for line in calib.read_text().splitlines() if not line.startswith("P2"))
    )
    with pytest.raises(ConverterError, match=r"calib\.txt: no line 'P2:'"):
        convert(root, tmp_path / "out", KittiOptions(camera=2))
