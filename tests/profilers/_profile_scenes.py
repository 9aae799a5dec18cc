"""Generated image pairs with known properties for the profiler tests.

Everything is a plane seen through homographies, so each pair's geometry is exact:

- :func:`rotation_pair`: a camera that only rotates (``H = K R K^-1``), the textbook case a
  homography explains completely (high H/F ratio, zero parallax);
- :func:`two_plane_pair`: a translating camera looking at a far textured plane with a near
  textured plane in front of it, so the matches need an essential matrix (parallax, low H/F);
- blurred, textureless and re-exposed variants of one image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

WIDTH, HEIGHT = 640, 480
K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Pair:
    """Two RGB images with intrinsics and the true ``cam1_from_cam0`` rotation and translation."""

    image0: np.ndarray
    image1: np.ndarray
    K0: np.ndarray
    K1: np.ndarray
    R: np.ndarray
    t: np.ndarray


def texture(seed: int, size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    """A colourful texture with blobs, corners and noise that every detector finds features in."""
    width, height = size
    rng = np.random.default_rng(seed)
    low = cv2.resize(
        rng.uniform(40, 215, (12, 16, 3)).astype(np.float32),
        (width, height),
        interpolation=cv2.INTER_CUBIC,
    )
    image = np.clip(low, 0, 255).astype(np.uint8)
    for _ in range(width * height // 500):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            cv2.circle(image, (x, y), int(rng.integers(3, 20)), colour, -1, cv2.LINE_AA)
        else:
            w, h = (int(v) for v in rng.integers(3, 30, 2))
            cv2.rectangle(image, (x, y), (x + w, y + h), colour, -1)
    return np.clip(image + rng.normal(0, 8, image.shape), 0, 255).astype(np.uint8)


def smooth_texture(seed: int, size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    """A low-frequency colour texture (cubic-upsampled noise): what dense flow tracks well."""
    width, height = size
    rng = np.random.default_rng(seed)
    low = rng.uniform(0, 255, (max(2, height // 24), max(2, width // 24), 3)).astype(np.float32)
    smooth = cv2.resize(low, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(smooth, 0, 255).astype(np.uint8)


def shifted_pair(shift: tuple[int, int], seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Two crops of one smooth texture, image 1 shifted by ``shift`` (dx, dy) pixels."""
    dx, dy = shift
    margin = 64
    source = smooth_texture(seed, (WIDTH + 2 * margin, HEIGHT + 2 * margin))
    crop0 = source[margin : margin + HEIGHT, margin : margin + WIDTH]
    crop1 = source[margin + dy : margin + dy + HEIGHT, margin + dx : margin + dx + WIDTH]
    return crop0, crop1


def rolled(image: np.ndarray, angle_deg: float) -> np.ndarray:
    """The image rotated about its centre (a camera rolling about its optical axis)."""
    centre = ((image.shape[1] - 1) / 2, (image.shape[0] - 1) / 2)
    matrix = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    return cv2.warpAffine(
        image, matrix, (image.shape[1], image.shape[0]), borderMode=cv2.BORDER_REFLECT
    )


def rotation(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    matrix, _ = cv2.Rodrigues(np.radians([pitch_deg, yaw_deg, roll_deg]))
    return matrix


def _plane_homography(R: np.ndarray, t: np.ndarray, depth: float) -> np.ndarray:
    """Pixel map image 0 → image 1 induced by the fronto-parallel plane Z = depth of camera 0."""
    normal = np.array([0.0, 0.0, 1.0])
    return K @ (R + np.outer(t, normal) / depth) @ np.linalg.inv(K)


def _render_plane(source: np.ndarray, source_K: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Warp a source image, whose pixels relate to camera 0 by ``K @ inv(source_K)``, by H."""
    to_view0 = K @ np.linalg.inv(source_K)
    return cv2.warpPerspective(source, H @ to_view0, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR)


def rotation_pair(yaw_deg: float = 6.0, pitch_deg: float = 3.0, seed: int = 1) -> Pair:
    """A purely rotating camera: image 1 = image 0 mapped by ``K R K^-1`` (no parallax)."""
    # The source is wider than the view, so the rotated view has no empty border.
    margin = 160
    source = texture(seed, (WIDTH + 2 * margin, HEIGHT + 2 * margin))
    source_K = K.copy()
    source_K[:2, 2] += margin
    R = rotation(yaw_deg, pitch_deg)
    image0 = _render_plane(source, source_K, np.eye(3))
    image1 = _render_plane(source, source_K, K @ R @ np.linalg.inv(K))
    return Pair(image0, image1, K, K, R, np.zeros(3))


def two_plane_pair(seed: int = 2, baseline: float = 0.5, yaw_deg: float = 4.0) -> Pair:
    """A sideways-moving camera seeing a far plane (Z = 8) behind a near one (Z = 2.5)."""
    margin = 240
    far = texture(seed, (WIDTH + 2 * margin, HEIGHT + 2 * margin))
    near = texture(seed + 100, (WIDTH + 2 * margin, HEIGHT + 2 * margin))
    source_K = K.copy()
    source_K[:2, 2] += margin
    # The near plane covers the central third of image 0 (a box in camera-0 pixels).
    mask_source = np.zeros(near.shape[:2], dtype=np.uint8)
    cv2.rectangle(mask_source, (margin + 200, margin + 120), (margin + 440, margin + 360), 255, -1)
    R = rotation(yaw_deg, 0.0)
    t = np.array([-baseline, 0.0, 0.0])
    views = []
    for H_far, H_near in (
        (np.eye(3), np.eye(3)),
        (_plane_homography(R, t, 8.0), _plane_homography(R, t, 2.5)),
    ):
        background = _render_plane(far, source_K, H_far)
        foreground = _render_plane(near, source_K, H_near)
        mask = _render_plane(mask_source, source_K, H_near) > 127
        views.append(np.where(mask[..., None], foreground, background))
    return Pair(views[0], views[1], K, K, R, t / np.linalg.norm(t))


def blurred(image: np.ndarray, sigma: float = 4.0) -> np.ndarray:
    return cv2.GaussianBlur(image, (0, 0), sigma)


def textureless(level: int = 128) -> np.ndarray:
    """A flat gray image: no corners, no matches, nothing to fit."""
    return np.full((HEIGHT, WIDTH, 3), level, dtype=np.uint8)


def reexposed(image: np.ndarray, gain: float, offset: float) -> np.ndarray:
    """``gain * image + offset``, clipped: a brightness / contrast change."""
    return np.clip(image.astype(np.float64) * gain + offset, 0, 255).astype(np.uint8)
