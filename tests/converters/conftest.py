"""A synthetic scene with known cameras, shared by the converter tests (fixture ``scene``).

Every fixture writes its source format from the same ground truth: world points and
``cam_from_world`` poses. The convention check then holds each written pair against
``T_0to1 = T_c1_w @ inv(T_c0_w)`` and re-projects the world points: with camera-0 coordinates
``x0`` and camera-1 coordinates ``x1`` of the same point, ``x1 = R x0 + t`` must hold.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tools.core.dataset import Dataset

POINTS = np.random.default_rng(7).uniform([-1, -1, 4], [1, 1, 6], size=(20, 3))


def cam_from_world(
    center: tuple[float, float, float], rotvec_deg: tuple[float, float, float]
) -> np.ndarray:
    """4×4 ``cam_from_world`` of a camera at ``center`` with rotation ``R`` (camera←world)."""
    R = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.asarray(center, dtype=float)
    return T


# Camera 0 at the origin, camera 1 one unit along +x, both unrotated: t must be (-1, 0, 0).
HAND_MADE = (cam_from_world((0, 0, 0), (0, 0, 0)), cam_from_world((1, 0, 0), (0, 0, 0)))
# A few generic cameras looking roughly along +z at POINTS.
CAMERAS = [
    cam_from_world((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    cam_from_world((0.4, 0.1, 0.1), (2.0, -6.0, 1.0)),
    cam_from_world((0.9, -0.2, 0.3), (-3.0, -12.0, 4.0)),
    cam_from_world((1.5, 0.2, -0.2), (5.0, -20.0, -2.0)),
]


def relative(T_c0_w: np.ndarray, T_c1_w: np.ndarray) -> np.ndarray:
    """The expected ``cam1_from_cam0``."""
    return T_c1_w @ np.linalg.inv(T_c0_w)


def write_image(path: Path, width: int = 64, height: int = 48, seed: int = 0) -> Path:
    """A small textured image (PNG or JPEG by suffix) with pixels that differ per seed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 256, size=(height // 8 + 1, width // 8 + 1, 3), dtype=np.uint8)
    pixels = cv2.resize(pixels, (width, height), interpolation=cv2.INTER_NEAREST)
    assert cv2.imwrite(str(path), pixels)
    return path


def assert_convention(
    dataset: Dataset, truth: dict[str, tuple[np.ndarray, np.ndarray]], atol: float = 1e-9
) -> None:
    """Each pair's ``T_0to1`` maps camera-0 coordinates of the world points to camera 1's."""
    assert {pair.pair_id for pair in dataset} == set(truth)
    homogeneous = np.c_[POINTS, np.ones(len(POINTS))].T
    for pair in dataset:
        T_c0_w, T_c1_w = truth[pair.pair_id]
        assert pair.cam1_from_cam0 is not None
        T = pair.cam1_from_cam0.matrix()
        np.testing.assert_allclose(T, relative(T_c0_w, T_c1_w), atol=atol)
        x0 = (T_c0_w @ homogeneous)[:3]
        x1 = (T_c1_w @ homogeneous)[:3]
        np.testing.assert_allclose(
            pair.cam1_from_cam0.rotation @ x0 + pair.cam1_from_cam0.translation[:, None],
            x1,
            atol=atol * 10,
        )


def assert_hand_made(dataset: Dataset, pair_id: str, atol: float = 1e-9) -> None:
    """The hand-made pair: identity rotation and t = (-1, 0, 0)."""
    pair = next(p for p in dataset if p.pair_id == pair_id)
    assert pair.cam1_from_cam0 is not None
    np.testing.assert_allclose(pair.cam1_from_cam0.rotation, np.eye(3), atol=atol)
    np.testing.assert_allclose(pair.cam1_from_cam0.translation, [-1.0, 0.0, 0.0], atol=atol)


KITTI_K = np.array([[70.0, 0.0, 31.5], [0.0, 70.0, 23.5], [0.0, 0.0, 1.0]])
KITTI_BASELINE = 0.54  # metres, the right camera sits this far along +x of the left one


def write_kitti(root: Path, sequence: str, cam_from_world: list[np.ndarray]) -> Path:
    """``root/sequences/NN/{image_0,image_1,calib.txt}`` and ``root/poses/NN.txt`` (cam0→world).

    ``calib.txt`` holds rectified ``P_c = K [I | -offset_c]`` for cameras at x = 0, the baseline,
    0.06 and baseline + 0.06 (the layout of KITTI's P0..P3).
    """
    folder = root / "sequences" / sequence
    for k in range(len(cam_from_world)):
        for camera in (0, 1):
            write_image(folder / f"image_{camera}" / f"{k:06d}.png", seed=10 * k + camera)
    offsets = (0.0, KITTI_BASELINE, 0.06, KITTI_BASELINE + 0.06)
    calib = [
        f"P{c}: "
        + " ".join(repr(float(v)) for v in (KITTI_K @ np.c_[np.eye(3), [-x, 0.0, 0.0]]).ravel())
        for c, x in enumerate(offsets)
    ]
    (folder / "calib.txt").write_text("\n".join(calib) + "\nTr: " + " ".join(["0"] * 12) + "\n")
    (root / "poses").mkdir(parents=True, exist_ok=True)
    lines = [" ".join(repr(float(v)) for v in np.linalg.inv(T)[:3].ravel()) for T in cam_from_world]
    (root / "poses" / f"{sequence}.txt").write_text("\n".join(lines) + "\n")
    return root


class SyntheticScene:
    """The helpers above, handed to tests through the ``scene`` fixture.

    (The tests run with ``--import-mode=importlib``, so a helper module beside them is not
    importable; a fixture is.)
    """

    points = POINTS
    hand_made = HAND_MADE
    cameras = CAMERAS
    cam_from_world = staticmethod(cam_from_world)
    relative = staticmethod(relative)
    write_image = staticmethod(write_image)
    assert_convention = staticmethod(assert_convention)
    assert_hand_made = staticmethod(assert_hand_made)
    write_kitti = staticmethod(write_kitti)
    kitti_K = KITTI_K
    kitti_baseline = KITTI_BASELINE


@pytest.fixture
def scene() -> SyntheticScene:
    """Known cameras and points, image writing and the convention checks."""
    return SyntheticScene()
