"""COLMAP converter: text and binary models, co-visibility, camera models, the convention."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tools.converters.colmap import ColmapOptions, convert
from tools.converters.common import CommonOptions, ConverterError
from tools.core.dataset import load_dataset
from tools.core.pose import scale_intrinsics

# name, camera id, 3D point ids it observes; image ids are deliberately not 1..N.
IMAGES = [
    (10, "frame_0.jpg", 1, range(1, 201)),
    (20, "frame_1.jpg", 1, range(51, 251)),
    (30, "seq/frame_2.jpg", 2, [*range(201, 301), *range(1, 21)]),
    (40, "frame_3.jpg", 2, range(1, 121)),
    (50, "unseen.jpg", 1, []),  # registered without observations: a blank points line
]
CAMERAS = {
    1: ("PINHOLE", 64, 48, (60.0, 61.0, 32.0, 24.0)),
    2: ("SIMPLE_PINHOLE", 128, 96, (120.0, 64.0, 48.0)),
}  # files are 64x48: K scales
MODEL_IDS = {"SIMPLE_PINHOLE": 0, "PINHOLE": 1, "SIMPLE_RADIAL": 2}


def _qt(T: np.ndarray) -> list[float]:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return [float(v) for v in (w, x, y, z, *T[:3, 3])]


def _tracks() -> dict[int, list[tuple[int, int]]]:
    tracks: dict[int, list[tuple[int, int]]] = {}
    for image_id, _, _, ids in IMAGES:
        for index, point_id in enumerate(ids):
            tracks.setdefault(point_id, []).append((image_id, 2 * index + 1))
    return tracks


def _error(point_id: int) -> float:
    return 2.0 if 51 <= point_id <= 100 else 0.5


def write_text_model(scene, project: Path, cameras=CAMERAS, poses=None) -> Path:
    poses = poses or scene.cameras
    model = project / "sparse" / "0"
    model.mkdir(parents=True)
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
    ]
    lines += [
        f"{cid} {m} {w} {h} " + " ".join(map(repr, p)) for cid, (m, w, h, p) in cameras.items()
    ]
    (model / "cameras.txt").write_text("\n".join(lines) + "\n")
    lines = [
        "# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
    ]
    for k, (image_id, name, camera_id, ids) in enumerate(IMAGES):
        pose = poses[k] if k < len(poses) else np.eye(4)
        lines.append(f"{image_id} " + " ".join(map(repr, _qt(pose))) + f" {camera_id} {name}")
        # Every point observation, plus one 2D point without a 3D point (id -1).
        lines.append(
            " ".join([*(f"{i}.5 {i}.25 {p}" for i, p in enumerate(ids)), "1 2 -1"]) if ids else ""
        )
        if k < len(poses):
            scene.write_image(project / "images" / name, 64, 48, seed=k)
    (model / "images.txt").write_text("\n".join(lines) + "\n")
    lines = ["# 3D point list with one line of data per point:"]
    for point_id, track in sorted(_tracks().items()):
        lines.append(
            f"{point_id} 0.1 0.2 5.0 10 20 30 {_error(point_id)} "
            + " ".join(f"{i} {j}" for i, j in track)
        )
    (model / "points3D.txt").write_text("\n".join(lines) + "\n")
    return model


def write_binary_model(scene, project: Path) -> Path:
    model = project / "sparse" / "bin"
    model.mkdir(parents=True)
    data = struct.pack("<Q", len(CAMERAS))
    for cid, (model_name, w, h, params) in CAMERAS.items():
        data += struct.pack("<iiQQ", cid, MODEL_IDS[model_name], w, h)
        data += struct.pack(f"<{len(params)}d", *params)
    (model / "cameras.bin").write_bytes(data)
    data = struct.pack("<Q", len(IMAGES))
    for k, (image_id, name, camera_id, ids) in enumerate(IMAGES):
        pose = scene.cameras[k] if k < len(scene.cameras) else np.eye(4)
        data += struct.pack("<idddddddi", image_id, *_qt(pose), camera_id)
        data += name.encode() + b"\x00"
        points = [(i + 0.5, i + 0.25, p) for i, p in enumerate(ids)] + [(1.0, 2.0, -1)]
        data += struct.pack("<Q", len(points))
        for x, y, p in points:
            data += struct.pack("<ddq", x, y, p)
    (model / "images.bin").write_bytes(data)
    tracks = _tracks()
    data = struct.pack("<Q", len(tracks))
    for point_id, track in sorted(tracks.items()):
        data += struct.pack("<QdddBBBd", point_id, 0.1, 0.2, 5.0, 10, 20, 30, _error(point_id))
        data += struct.pack("<Q", len(track))
        for i, j in track:
            data += struct.pack("<ii", i, j)
    (model / "points3D.bin").write_bytes(data)
    return model


def _truth(scene, index_pairs: list[tuple[int, int]]) -> dict:
    names = [name for _, name, _, _ in IMAGES]
    truth = {}
    for a, b in index_pairs:
        first, second = sorted((a, b), key=lambda k: names[k])
        label = [
            Path(names[k]).with_suffix("").as_posix().replace("/", "-") for k in (first, second)
        ]
        truth[f"project_{label[0]}_{label[1]}"] = (scene.cameras[first], scene.cameras[second])
    return truth


def test_text_model_pairs_by_covisibility(scene, tmp_path: Path) -> None:
    model = write_text_model(scene, tmp_path / "project")
    result = convert(model, tmp_path / "out")  # default: >= 100 co-visible points
    dataset = load_dataset(tmp_path / "out")
    scene.assert_convention(dataset, _truth(scene, [(0, 1), (0, 3)]))
    assert result.scenes == ("project",)
    by_id = {p.pair_id: p for p in dataset}
    # COLMAP's principal point is shifted by -0.5 px to the OpenCV convention...
    assert by_id["project_frame_0_frame_1"].K0 == [
        [60.0, 0.0, 31.5],
        [0.0, 61.0, 23.5],
        [0.0, 0.0, 1.0],
    ]
    # ... and a 128x96 camera whose files are 64x48 gets K scaled to the files.
    expected = scale_intrinsics(np.array([[120.0, 0, 63.5], [0, 120.0, 47.5], [0, 0, 1]]), 0.5, 0.5)
    np.testing.assert_allclose(by_id["project_frame_0_frame_3"].K1, expected)

    convert(model, tmp_path / "out50", ColmapOptions(min_covisible=50))
    dataset = load_dataset(tmp_path / "out50")
    scene.assert_convention(dataset, _truth(scene, [(0, 1), (0, 3), (1, 2), (1, 3)]))
    image = next(p for p in dataset if "seq-frame_2" in p.pair_id).image1
    assert image.relative_to(tmp_path / "out50").as_posix() == "images/project/seq/frame_2.jpg"


def test_point_filters_and_rotation_range(scene, tmp_path: Path) -> None:
    model = write_text_model(scene, tmp_path / "project")
    # Points 51-100 have 2 px error: (0, 1) keeps exactly 100 shared points, (0, 3) only 70.
    convert(model, tmp_path / "out", ColmapOptions(max_point_error=1.0))
    assert [p.pair_id for p in load_dataset(tmp_path / "out")] == ["project_frame_0_frame_1"]
    convert(
        model,
        tmp_path / "out2",
        ColmapOptions(min_covisible=50),
        CommonOptions(min_rotation=7.0, max_rotation=15.0),
    )
    angles = [
        np.degrees(np.linalg.norm(Rotation.from_matrix(p.cam1_from_cam0.rotation).as_rotvec()))
        for p in load_dataset(tmp_path / "out2")
    ]
    assert angles and all(7.0 <= a <= 15.0 for a in angles)


def test_binary_model_gives_the_same_pairs(scene, tmp_path: Path) -> None:
    write_text_model(scene, tmp_path / "project")
    binary = write_binary_model(scene, tmp_path / "project")
    convert(tmp_path / "project" / "sparse" / "0", tmp_path / "a" / "out")
    convert(binary, tmp_path / "b" / "out", ColmapOptions(scene="project"))
    text_records = (tmp_path / "a" / "out" / "pairs.jsonl").read_text().splitlines()
    binary_records = (tmp_path / "b" / "out" / "pairs.jsonl").read_text().splitlines()
    assert len(text_records) == len(binary_records) == 2
    for a, b in zip(text_records, binary_records, strict=True):
        a_rec, b_rec = json.loads(a), json.loads(b)
        np.testing.assert_allclose(a_rec.pop("T_0to1"), b_rec.pop("T_0to1"), atol=1e-12)
        assert a_rec == b_rec
    (binary / "images.bin").write_bytes((binary / "images.bin").read_bytes()[:-10])
    with pytest.raises(ConverterError, match=r"images\.bin: truncated"):
        convert(binary, tmp_path / "c")


def test_hand_made_translation_along_x(scene, tmp_path: Path) -> None:
    model = write_text_model(scene, tmp_path / "project", poses=list(scene.hand_made))
    convert(model, tmp_path / "out", ColmapOptions(min_covisible=130))  # only (0, 1): 150
    scene.assert_hand_made(load_dataset(tmp_path / "out"), "project_frame_0_frame_1")


def test_distorted_camera_is_refused_with_advice(scene, tmp_path: Path) -> None:
    cameras = {**CAMERAS, 2: ("SIMPLE_RADIAL", 64, 48, (60.0, 32.0, 24.0, 0.01))}
    model = write_text_model(scene, tmp_path / "project", cameras=cameras)
    with pytest.raises(
        ConverterError,
        match=r"cameras\.txt:4: camera 2 has model SIMPLE_RADIAL"
        r".*image_undistorter",
    ):
        convert(model, tmp_path / "out")


def test_malformed_images_line(scene, tmp_path: Path) -> None:
    model = write_text_model(scene, tmp_path / "project")
    lines = (model / "images.txt").read_text().splitlines()
    lines[2] = lines[2].replace(lines[2].split()[1], "x", 1)
    (model / "images.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(ConverterError, match=r"images\.txt:3: pose: not a number: 'x'"):
        convert(model, tmp_path / "out")


def test_image_with_another_aspect_ratio_is_refused(scene, tmp_path: Path) -> None:
    model = write_text_model(scene, tmp_path / "project")
    scene.write_image(tmp_path / "project" / "images" / "frame_1.jpg", 64, 64)
    with pytest.raises(
        ConverterError,
        match=r"frame_1\.jpg is 64x64 but the size its "
        r"intrinsics are for is 64x48",
    ):
        convert(model, tmp_path / "out")
