"""TUM RGB-D converter: interpolation, skipping, intrinsics and the pose convention."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tools.converters.common import CommonOptions, ConverterError
from tools.converters.tum import CALIBRATIONS, TumOptions, convert
from tools.core.dataset import load_dataset

BASE = 1305031102.0
OMEGA = np.radians([3.0, 25.0, -4.0])  # body-frame angular velocity, rad/s
R_START = Rotation.from_rotvec(np.radians([5.0, -10.0, 2.0]))


def world_from_cam(t: float) -> np.ndarray:
    """The analytic trajectory: linear position and constant body-frame angular velocity.

    Slerp between two samples of it and linear interpolation of the position are exact, so the
    converter's interpolated poses must match to float precision.
    """
    s = t - BASE
    T = np.eye(4)
    T[:3, :3] = (R_START * Rotation.from_rotvec(OMEGA * s)).as_matrix()
    T[:3, 3] = [0.5 * s - 0.2, 0.1 * s, 0.05 * s + 0.1]
    return T


def write_tum(
    scene,
    folder: Path,
    gt_times: list[float],
    image_stamps: list[str],
    pose_of=world_from_cam,
    flip_signs: bool = True,
) -> Path:
    """A TUM sequence folder: rgb/ images, rgb.txt and groundtruth.txt (tx ty tz qx qy qz qw)."""
    folder.mkdir(parents=True)
    lines = ["# color images", "# file: 'synthetic'", "# timestamp filename"]
    for k, stamp in enumerate(image_stamps):
        scene.write_image(folder / "rgb" / f"{stamp}.png", seed=k)
        lines.append(f"{stamp} rgb/{stamp}.png")
    (folder / "rgb.txt").write_text("\n".join(lines) + "\n")
    gt = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for k, t in enumerate(gt_times):
        T = pose_of(t)
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        if flip_signs and k % 2:
            q = -q  # q and -q are the same rotation; interpolation must not care
        gt.append(" ".join(repr(float(v)) for v in (t, *T[:3, 3], *q)))
    (folder / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    return folder


@pytest.fixture
def sequence(scene, tmp_path: Path) -> tuple[Path, list[str]]:
    # 100 Hz ground truth over 1 s with a 100 ms drop-out between 0.50 and 0.60 s.
    gt_times = [BASE + 0.01 * k for k in range(101) if not 50 < k < 60]
    offsets = [-0.05, 0.013, 0.113, 0.213, 0.313, 0.413, 0.553, 0.713, 0.813, 1.05]
    stamps = [f"{BASE + o:.6f}" for o in offsets]
    folder = write_tum(scene, tmp_path / "rgbd_dataset_freiburg3_synthetic", gt_times, stamps)
    valid = [s for s, o in zip(stamps, offsets, strict=True) if o not in (-0.05, 0.553, 1.05)]
    return folder, valid


def test_interpolated_poses_match_the_analytic_trajectory(scene, sequence, tmp_path: Path) -> None:
    folder, valid = sequence
    result = convert(folder, tmp_path / "out", TumOptions(gaps=(1, 2), stride=1))
    dataset = load_dataset(tmp_path / "out")
    name = "freiburg3_synthetic"
    truth = {}
    for i, j in [(i, i + g) for g in (1, 2) for i in range(len(valid) - g)]:
        T_c0_w = np.linalg.inv(world_from_cam(float(valid[i])))
        T_c1_w = np.linalg.inv(world_from_cam(float(valid[j])))
        truth[f"{name}_{valid[i]}_{valid[j]}"] = (T_c0_w, T_c1_w)
    assert result.pairs == len(truth) == 11
    scene.assert_convention(dataset, truth, atol=1e-7)
    # T_0to1 = inv(T_w_c1) @ T_w_c0, stated the TUM way as well.
    first = dataset.pairs[0]
    expected = np.linalg.inv(world_from_cam(float(valid[1]))) @ world_from_cam(float(valid[0]))
    np.testing.assert_allclose(first.cam1_from_cam0.matrix(), expected, atol=1e-7)
    assert first.K0 == [[535.4, 0.0, 320.1], [0.0, 539.2, 247.6], [0.0, 0.0, 1.0]]
    assert first.image0.read_bytes() == (folder / "rgb" / f"{valid[0]}.png").read_bytes()
    source = (tmp_path / "out" / "SOURCE.md").read_text()
    assert "tools.converters.tum" in source and str(folder) in source
    assert "2 lie outside the ground-truth time range and 1 in ground-truth gaps" in source


def test_hand_made_translation_along_x(scene, tmp_path: Path) -> None:
    # Camera 1 sits one unit along world +x from camera 0, both unrotated: t = (-1, 0, 0).
    def step(t: float) -> np.ndarray:
        T = np.eye(4)
        T[0, 3] = t - BASE
        return T

    folder = write_tum(
        scene,
        tmp_path / "rgbd_dataset_freiburg3_step",
        [BASE, BASE + 1.0],
        [f"{BASE:.6f}", f"{BASE + 1:.6f}"],
        pose_of=step,
        flip_signs=False,
    )
    convert(folder, tmp_path / "out", TumOptions(gaps=(1,), stride=1, max_gap=2.0))
    dataset = load_dataset(tmp_path / "out")
    assert len(dataset) == 1
    scene.assert_hand_made(dataset, dataset.pairs[0].pair_id)
    x0 = scene.points[0]  # camera 0 = world here
    t = dataset.pairs[0].cam1_from_cam0
    np.testing.assert_allclose(t.rotation @ x0 + t.translation, x0 - [1, 0, 0], atol=1e-12)


def test_rotation_range_and_stride(sequence, tmp_path: Path) -> None:
    folder, valid = sequence
    # 25 deg/s dominates: gap-2 pairs (0.2 s) turn ~5.1 deg, gap-1 pairs ~2.5 deg.
    common = CommonOptions(min_rotation=4.0)
    result = convert(folder, tmp_path / "out", TumOptions(gaps=(1, 2), stride=2), common)
    dataset = load_dataset(tmp_path / "out")
    assert result.pairs == len(dataset) > 0
    anchors = {valid[i] for i in range(0, len(valid), 2)}
    for pair in dataset:
        assert pair.pair_id.split("_")[-2] in anchors
        angle = np.degrees(
            np.linalg.norm(Rotation.from_matrix(pair.cam1_from_cam0.rotation).as_rotvec())
        )
        assert angle >= 4.0


def test_fr1_images_are_undistorted_with_the_published_calibration(scene, tmp_path: Path) -> None:
    folder = write_tum(
        scene,
        tmp_path / "rgbd_dataset_freiburg1_xyz",
        [BASE + 0.01 * k for k in range(30)],
        [f"{BASE + 0.05:.6f}", f"{BASE + 0.15:.6f}"],
    )
    for path in (folder / "rgb").iterdir():
        scene.write_image(path, 640, 480, seed=3)
    convert(folder, tmp_path / "out", TumOptions(gaps=(1,), stride=1))
    pair = load_dataset(tmp_path / "out").pairs[0]
    fr1 = CALIBRATIONS["fr1"]
    assert [[fr1.fx, 0.0, fr1.cx], [0.0, fr1.fy, fr1.cy], [0.0, 0.0, 1.0]] == pair.K0
    assert pair.image0.read_bytes() != (folder / "rgb" / pair.image0.name).read_bytes()
    assert "undistorted" in (tmp_path / "out" / "SOURCE.md").read_text()


def test_explicit_K_and_unknown_camera(scene, tmp_path: Path) -> None:
    folder = write_tum(
        scene,
        tmp_path / "my_sequence",
        [BASE, BASE + 0.01, BASE + 0.02],
        [f"{BASE + 0.005:.6f}", f"{BASE + 0.015:.6f}"],
    )
    with pytest.raises(ConverterError, match="--K"):
        convert(folder, tmp_path / "out", TumOptions(gaps=(1,), stride=1))
    convert(folder, tmp_path / "out", TumOptions(K=(500.0, 501.0, 31.5, 23.5), gaps=(1,), stride=1))
    pair = load_dataset(tmp_path / "out").pairs[0]
    assert pair.K1 == [[500.0, 0.0, 31.5], [0.0, 501.0, 23.5], [0.0, 0.0, 1.0]]
    assert pair.scene == "my_sequence"


def test_malformed_ground_truth_names_file_and_line(sequence, tmp_path: Path) -> None:
    folder, _ = sequence
    gt = folder / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    lines[3] = " ".join(lines[3].split()[:7])  # 7 values instead of 8
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConverterError, match=r"groundtruth\.txt:4: expected 8 values"):
        convert(folder, tmp_path / "out")
    lines[3] = lines[4].replace(lines[4].split()[1], "abc", 1)
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConverterError, match=r"groundtruth\.txt:4: .*'abc'"):
        convert(folder, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_missing_image_is_named(sequence, tmp_path: Path) -> None:
    folder, valid = sequence
    (folder / "rgb" / f"{valid[2]}.png").unlink()
    with pytest.raises(
        ConverterError,
        match=rf"image file not found: .*{valid[2]}\.png "
        r"\(referenced at .*rgb\.txt:\d+\)",
    ):
        convert(folder, tmp_path / "out", TumOptions(gaps=(1,), stride=1))
    # Nothing half-written is left behind: no OUT and no staging folder.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rgbd_dataset_freiburg3_synthetic"]
