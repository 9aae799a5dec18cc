"""Synthetic two-view scenes with known ground truth for the estimator tests.

``render_pair`` ray-casts the inside of a textured box (left/right walls, floor, ceiling, back
wall: real depth variation, so the essential matrix is well defined) from two cameras with a
known ``cam1_from_cam0``. Everything is deterministic and runs in milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tools.core.pose import RelativePose

TEXTURE_SIZE = 1024
TEXTURE_PX_PER_UNIT = 110.0
# Box planes n·X = c in world (= camera 0) coordinates, with a texture offset each so that
# no two walls show the same pattern.
BOX_PLANES = (
    (np.array([1.0, 0.0, 0.0]), -3.0, (0, 0)),
    (np.array([1.0, 0.0, 0.0]), 3.0, (300, 500)),
    (np.array([0.0, 1.0, 0.0]), -2.0, (600, 100)),
    (np.array([0.0, 1.0, 0.0]), 2.0, (150, 800)),
    (np.array([0.0, 0.0, 1.0]), 8.0, (450, 350)),
)


def make_texture(seed: int = 0, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A colourful texture with blobs, corners and fine noise (every detector finds features)."""
    rng = np.random.default_rng(seed)
    low = cv2.resize(
        rng.uniform(40, 215, (16, 16, 3)).astype(np.float32),
        (size, size),
        interpolation=cv2.INTER_CUBIC,
    )
    texture = np.clip(low, 0, 255).astype(np.uint8)
    for _ in range(900):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = (int(v) for v in rng.integers(0, size, 2))
        r = int(rng.integers(4, 28))
        if rng.random() < 0.5:
            cv2.circle(texture, (x, y), r, colour, -1, lineType=cv2.LINE_AA)
        else:
            w, h = (int(v) for v in rng.integers(4, 40, 2))
            cv2.rectangle(texture, (x, y), (x + w, y + h), colour, -1)
    noise = rng.normal(0, 12, texture.shape)
    return np.clip(texture + noise, 0, 255).astype(np.uint8)


def look_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """cam_from_world rotation for a camera turned by yaw (about y), pitch (x), roll (z)."""
    rotation, _ = cv2.Rodrigues(np.radians([pitch_deg, 0.0, 0.0]))
    yaw, _ = cv2.Rodrigues(np.radians([0.0, yaw_deg, 0.0]))
    roll, _ = cv2.Rodrigues(np.radians([0.0, 0.0, roll_deg]))
    return (roll @ rotation @ yaw).T


def render_view(
    texture: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    size: tuple[int, int],
    supersample: int = 2,
) -> np.ndarray:
    """Render the box seen by camera ``x_cam = R x_world + t``; returns HxWx3 uint8 RGB."""
    width, height = size
    scale = supersample
    Ks = K.copy()
    Ks[:2] *= scale
    Ks[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    Ks[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    u, v = np.meshgrid(np.arange(width * scale), np.arange(height * scale))
    rays_cam = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(Ks).T
    rays = rays_cam @ R  # R^T d, world directions
    centre = -R.T @ t
    best = np.full(len(rays), np.inf)
    map_x = np.zeros(len(rays), np.float32)
    map_y = np.zeros(len(rays), np.float32)
    for normal, offset, (ox, oy) in BOX_PLANES:
        denominator = rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (offset - centre @ normal) / denominator
        hit = (s > 1e-6) & (s < best)
        points = centre + s[hit, None] * rays[hit]
        axes = [a for a in range(3) if normal[a] == 0]
        map_x[hit] = points[:, axes[0]] * TEXTURE_PX_PER_UNIT + ox
        map_y[hit] = points[:, axes[1]] * TEXTURE_PX_PER_UNIT + oy
        best[hit] = s[hit]
    shape = (height * scale, width * scale)
    image = cv2.remap(
        texture,
        map_x.reshape(shape),
        map_y.reshape(shape),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT_101,
    )
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


@dataclass(frozen=True)
class SyntheticPair:
    image0: np.ndarray
    image1: np.ndarray
    K0: np.ndarray
    K1: np.ndarray
    cam1_from_cam0: RelativePose


def default_intrinsics(size: tuple[int, int]) -> np.ndarray:
    width, height = size
    focal = 0.9 * width
    return np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])


def render_pair(
    size: tuple[int, int] = (320, 240),
    yaw_deg: float = 8.0,
    pitch_deg: float = -3.0,
    centre1: tuple[float, float, float] = (0.6, 0.15, 0.4),
    seed: int = 0,
) -> SyntheticPair:
    """Two views of the textured box: camera 0 at the origin (= world), camera 1 moved."""
    texture = make_texture(seed)
    K = default_intrinsics(size)
    R0, t0 = np.eye(3), np.zeros(3)
    R1 = look_rotation(yaw_deg, pitch_deg)
    t1 = -R1 @ np.asarray(centre1, dtype=float)
    image0 = render_view(texture, K, R0, t0, size)
    image1 = render_view(texture, K, R1, t1, size)
    return SyntheticPair(image0, image1, K, K.copy(), RelativePose.from_Rt(R1, t1))


def sampson_errors(
    points0: np.ndarray, points1: np.ndarray, K0: np.ndarray, K1: np.ndarray, pose: RelativePose
) -> np.ndarray:
    """(N,) Sampson distances in pixels of (N, 2) matches under ``cam1_from_cam0``."""
    t = pose.translation
    skew = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    F = np.linalg.inv(K1).T @ skew @ pose.rotation @ np.linalg.inv(K0)
    x0 = np.column_stack([points0, np.ones(len(points0))])
    x1 = np.column_stack([points1, np.ones(len(points1))])
    Fx0 = x0 @ F.T
    Ftx1 = x1 @ F
    numerator = np.sum(x1 * Fx0, axis=1) ** 2
    denominator = Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2
    return np.sqrt(numerator / np.maximum(denominator, 1e-12))
