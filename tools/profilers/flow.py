"""``profile_flow``: dense Farneback optical flow at low resolution.

Dense flow sees motion where sparse matchers find nothing (weak texture) and its spatial
variation separates a uniform image shift from rotation about the axis, zoom and parallax. At
160 px the flow costs a few milliseconds; the magnitudes are normalised by the image diagonal so
they do not depend on that resolution.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.profilers.base import ProfileResult, ProfilerTool, feature_output_model
from tools.profilers.images import PairImages

FlowOutput = feature_output_model("profile_flow", "FlowOutput")


class FlowConfig(BaseModel):
    """Settings of :class:`FlowProfiler` (Farneback parameters as in OpenCV's sample)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Long side of the images the flow is computed on.
    long_side: int = Field(160, ge=32)
    # Pyramid: 4 levels of 0.5 reach displacements of ~30% of the image at 160 px.
    pyramid_scale: float = Field(0.5, gt=0, lt=1)
    levels: int = Field(4, ge=1)
    # Averaging window (pixels at ``long_side``): larger is more robust, blurrier motion.
    window: int = Field(15, ge=3)
    iterations: int = Field(3, ge=1)
    poly_n: int = Field(5, ge=5)
    poly_sigma: float = Field(1.1, gt=0)
    # Fraction of the width/height cut from each side before the flow statistics.
    border_fraction: float = Field(0.1, ge=0, lt=0.5)
    # Fraction of flow vectors (closest to the median) the spatial spread is measured on.
    spread_keep: float = Field(0.9, gt=0, le=1)


def trimmed_spread(vectors: np.ndarray, keep: float) -> float:
    """RMS distance of (N, 2) flow vectors from their median, over the ``keep`` fraction closest.

    Farneback fails locally (occlusions, texture-less patches, large motion) with huge vectors;
    trimming the largest deviations keeps those few from dominating, while a real second motion
    covering a good part of the image (a near object under translation) still counts.
    """
    deviations = np.linalg.norm(vectors - np.median(vectors, axis=0), axis=1)
    kept = np.sort(deviations)[: max(1, int(keep * len(deviations)))]
    return float(np.sqrt(np.mean(kept**2)))


class FlowProfiler(ProfilerTool):
    """Farneback flow magnitude, spatial spread and warp residual between the two views."""

    tool_name = "profile_flow"
    output_model = FlowOutput

    def __init__(self, config: FlowConfig | None = None) -> None:
        super().__init__(
            "Dense Farneback optical flow at 160 px: median and 90th-percentile "
            "magnitude, spatial spread of the flow field and the warp residual."
        )
        self.config = config or FlowConfig()

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        config = self.config
        gray0 = images.view0.thumbnail(config.long_side, gray=True)
        gray1 = images.view1.thumbnail(config.long_side, gray=True)
        height, width = gray0.shape
        if gray1.shape != gray0.shape:
            # Flow needs equal sizes; a different aspect ratio distorts image 1 slightly, which
            # the normalised statistics tolerate.
            gray1 = cv2.resize(gray1, (width, height), interpolation=cv2.INTER_AREA)
        flow = cv2.calcOpticalFlowFarneback(
            gray0,
            gray1,
            None,
            config.pyramid_scale,
            config.levels,
            config.window,
            config.iterations,
            config.poly_n,
            config.poly_sigma,
            0,
        )
        diagonal = float(np.hypot(width, height))
        # Content entering at the borders has no correspondence and gets arbitrary flow, which
        # would dominate the spread of a plain shift: statistics use the inner field only.
        my, mx = round(height * config.border_fraction), round(width * config.border_fraction)
        inner = flow[my : height - my, mx : width - mx]
        magnitude = np.linalg.norm(inner, axis=2) / diagonal
        spread = trimmed_spread(inner.reshape(-1, 2), config.spread_keep) / diagonal
        columns, rows = np.meshgrid(
            np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32)
        )
        warped = cv2.remap(
            gray1,
            columns + flow[..., 0],
            rows + flow[..., 1],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        residual = float(np.mean(np.abs(gray0.astype(np.float32) - warped))) / 255.0
        return ProfileResult(
            {
                "flow_magnitude_median": float(np.median(magnitude)),
                "flow_magnitude_p90": float(np.percentile(magnitude, 90)),
                "flow_spatial_std": spread,
                "flow_warp_residual": residual,
            }
        )
