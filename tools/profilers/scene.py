"""``profile_scene``: scene-type and coarse semantic substitutes from colour, gradient, position.

No CLIP or SegFormer weights can be had offline here, so these are hand-made cues that run in a
few milliseconds at 160-320 px: sky (smooth bright or blue regions hanging from the top border),
vegetation (textured excess-green pixels), texture-less area (low local contrast) and an
uncalibrated outdoor score combining them. They are coarse on purpose: the ranker learns how
much to trust them, and a real model plugs into ``profile_models`` instead.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.profilers.base import (
    ProfileResult,
    ProfilerTool,
    combine_views,
    feature_output_model,
)
from tools.profilers.images import PairImages, ProfileView

SceneOutput = feature_output_model("profile_scene", "SceneOutput")


class SceneConfig(BaseModel):
    """Settings of :class:`SceneProfiler` (colour thresholds on OpenCV's 8-bit HSV:
    hue 0-180, saturation and value 0-255)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Long side of the colour analysis (sky, vegetation) and of the texture analysis.
    color_long_side: int = Field(160, ge=32)
    texture_long_side: int = Field(320, ge=32)
    # Local-std window (pixels) and the gray-level std below which a pixel is texture-less.
    texture_window: int = Field(7, ge=3)
    textureless_std: float = Field(3.0, gt=0)
    # Sky: smooth (local std below this), and blue (hue range, min saturation and value) or
    # bright and unsaturated (overcast).
    sky_max_std: float = Field(6.0, gt=0)
    sky_blue_hue: tuple[int, int] = (90, 135)
    sky_blue_min_saturation: int = 40
    sky_blue_min_value: int = 100
    sky_gray_min_value: int = 120
    # ... and, for the overcast case, at least this percentile of the image's own values: a
    # gray sky is the brightest part of its image, which a gray wall seldom is.
    sky_gray_min_percentile: float = Field(70.0, ge=0, le=100)
    sky_gray_max_saturation: int = 40
    # A sky region may cover at most this fraction of the bottom row (see sky_like_components).
    sky_max_bottom_cover: float = Field(0.5, ge=0, le=1)
    # Vegetation: excess green 2g - r - b on chromaticities, green hue, some saturation and
    # texture (a green wall is smooth, foliage is not).
    vegetation_min_excess_green: float = 0.06
    vegetation_hue: tuple[int, int] = (25, 95)
    vegetation_min_saturation: int = 40
    vegetation_min_value: int = 30
    vegetation_min_std: float = 4.0
    # Outdoor score = sigmoid(bias + w_sky * sky + w_veg * vegetation + w_top * top-lighting).
    outdoor_bias: float = -2.5
    outdoor_sky_weight: float = 12.0
    outdoor_vegetation_weight: float = 8.0
    outdoor_top_light_weight: float = 2.0


def local_std(gray: np.ndarray, window: int) -> np.ndarray:
    """Per-pixel gray-level standard deviation in a ``window`` × ``window`` box."""
    image = gray.astype(np.float32)
    mean = cv2.blur(image, (window, window))
    mean_sq = cv2.blur(image * image, (window, window))
    variance: np.ndarray = np.maximum(mean_sq - mean * mean, 0.0)
    return np.sqrt(variance)


def sky_like_components(mask: np.ndarray, max_bottom_cover: float) -> np.ndarray:
    """The connected components of a boolean mask that reach the top row and cover at most
    ``max_bottom_cover`` of the bottom row.

    Sky hangs from the top of a photo and ends at a horizon (or around a tall subject, which
    lets it reach the bottom in places); a bright region across most of the bottom is a wall, a
    studio backdrop or an empty frame instead.
    """
    if not mask[0].any():
        return np.zeros_like(mask)
    _, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    top_labels = np.unique(labels[0][mask[0]])
    bottom_cover = np.bincount(labels[-1][mask[-1]], minlength=labels.max() + 1) / mask.shape[1]
    sky_labels = [label for label in top_labels if bottom_cover[label] <= max_bottom_cover]
    result: np.ndarray = np.isin(labels, sky_labels) & mask
    return result


def scene_cues(view: ProfileView, config: SceneConfig) -> dict[str, float]:
    """Sky, vegetation and texture-less ratios and the outdoor score of one view."""
    rgb = view.thumbnail(config.color_long_side)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hue, saturation, value = (hsv[..., i].astype(np.int32) for i in range(3))
    smoothness = local_std(view.thumbnail(config.color_long_side, gray=True), 5)

    blue = (
        (hue >= config.sky_blue_hue[0])
        & (hue <= config.sky_blue_hue[1])
        & (saturation >= config.sky_blue_min_saturation)
        & (value >= config.sky_blue_min_value)
    )
    bright = max(
        config.sky_gray_min_value, float(np.percentile(value, config.sky_gray_min_percentile))
    )
    overcast = (value >= bright) & (saturation <= config.sky_gray_max_saturation)
    sky = sky_like_components(
        (blue | overcast) & (smoothness < config.sky_max_std), config.sky_max_bottom_cover
    )

    channels = rgb.astype(np.float32)
    chroma = channels / np.maximum(channels.sum(axis=2, keepdims=True), 1.0)
    excess_green = 2 * chroma[..., 1] - chroma[..., 0] - chroma[..., 2]
    vegetation = (
        (excess_green >= config.vegetation_min_excess_green)
        & (hue >= config.vegetation_hue[0])
        & (hue <= config.vegetation_hue[1])
        & (saturation >= config.vegetation_min_saturation)
        & (value >= config.vegetation_min_value)
        & (smoothness >= config.vegetation_min_std)
    )

    gray = view.thumbnail(config.texture_long_side, gray=True)
    textureless = local_std(gray, config.texture_window) < config.textureless_std

    # Daylight comes from above; indoor light is more even, so a brighter top third is weak
    # evidence of outdoors.
    third = value.shape[0] // 3
    top_light = max(0.0, float(value[:third].mean() - value[-third:].mean()) / 255.0)
    sky_ratio, vegetation_ratio = float(sky.mean()), float(vegetation.mean())
    z = (
        config.outdoor_bias
        + config.outdoor_sky_weight * sky_ratio
        + config.outdoor_vegetation_weight * vegetation_ratio
        + config.outdoor_top_light_weight * top_light
    )
    return {
        "scene_sky_ratio": sky_ratio,
        "scene_vegetation_ratio": vegetation_ratio,
        "scene_textureless_ratio": float(textureless.mean()),
        "scene_outdoor_score": float(1.0 / (1.0 + np.exp(-z))),
    }


class SceneProfiler(ProfilerTool):
    """Sky, vegetation and texture-less ratios and an outdoor score for each view."""

    tool_name = "profile_scene"
    output_model = SceneOutput

    def __init__(self, config: SceneConfig | None = None) -> None:
        super().__init__(
            "Scene substitutes from colour, gradient and position cues: sky, "
            "vegetation and texture-less ratios and an outdoor score per image."
        )
        self.config = config or SceneConfig()

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        first, second = (scene_cues(view, self.config) for view in images.views)
        return ProfileResult(combine_views(first, second, {"scene_outdoor_score": "mean"}))
