"""Descriptor matching for the OpenCV estimators: Lowe's ratio test, optionally mutual.

Float descriptors (SIFT) use the L2 norm, binary ones (ORB+TEBLID, AKAZE) the Hamming norm;
brute force is exact and fast enough at a few thousand keypoints per image.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np


def keypoint_array(keypoints: Sequence[cv2.KeyPoint]) -> np.ndarray:
    """OpenCV keypoints → (N, 2) float64 pixels (OpenCV puts pixel centres at integers too)."""
    if not keypoints:
        return np.zeros((0, 2))
    return np.array([kp.pt for kp in keypoints], dtype=np.float64)


def strongest(keypoints: Sequence[cv2.KeyPoint], limit: int) -> list[cv2.KeyPoint]:
    """The ``limit`` keypoints with the highest detector response (detectors without a cap)."""
    if len(keypoints) <= limit:
        return list(keypoints)
    return sorted(keypoints, key=lambda kp: -kp.response)[:limit]


def ratio_match(
    descriptors0: np.ndarray | None,
    descriptors1: np.ndarray | None,
    norm: int,
    ratio: float,
    mutual: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Match descriptors by nearest neighbour with Lowe's ratio test.

    Args:
        descriptors0: (N0, D) descriptors of image 0 (float32 for L2, uint8 for Hamming) or None.
        descriptors1: (N1, D) descriptors of image 1.
        norm: ``cv2.NORM_L2`` or ``cv2.NORM_HAMMING``.
        ratio: keep a match when best distance < ratio × second-best distance.
        mutual: also require image 1's nearest neighbour of the match to be the same point.

    Returns:
        (idx0, idx1, score): (M,) indices and (M,) score ``1 - best / second`` in [0, 1].
    """
    empty = np.zeros(0, dtype=np.int64)
    if (
        descriptors0 is None
        or descriptors1 is None
        or len(descriptors0) < 2
        or len(descriptors1) < 2
    ):
        return empty, empty, np.zeros(0)
    matcher = cv2.BFMatcher(norm)
    knn = matcher.knnMatch(descriptors0, descriptors1, k=2)
    idx0, idx1, score = [], [], []
    for candidates in knn:
        if len(candidates) < 2:
            continue
        best, second = candidates
        if best.distance < ratio * second.distance:
            idx0.append(best.queryIdx)
            idx1.append(best.trainIdx)
            score.append(1.0 - best.distance / max(second.distance, 1e-9))
    if not idx0:
        return empty, empty, np.zeros(0)
    i0, i1, s = np.array(idx0), np.array(idx1), np.array(score)
    if mutual:
        backward = matcher.match(descriptors1, descriptors0)
        nearest_in_0 = np.full(len(descriptors1), -1, dtype=np.int64)
        for match in backward:
            nearest_in_0[match.queryIdx] = match.trainIdx
        keep = nearest_in_0[i1] == i0
        i0, i1, s = i0[keep], i1[keep], s[keep]
    return i0, i1, s
