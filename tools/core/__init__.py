"""Pose basics shared by every tool: poses, pairs, candidates, metrics, data sets, images."""

from tools.core.candidate import Correspondences, EstimateStatus, PoseCandidate
from tools.core.pair import ImagePair
from tools.core.pose import Intrinsics, RelativePose

__all__ = [
    "Correspondences",
    "EstimateStatus",
    "ImagePair",
    "Intrinsics",
    "PoseCandidate",
    "RelativePose",
]
