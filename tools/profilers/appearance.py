"""``profile_appearance``: how different the two images look as a whole.

Substitutes for the paper's DINOv2 appearance change that run in a few milliseconds: colour
histograms (illumination, white balance, season), a gist-like gradient layout descriptor
(viewpoint and layout change), tiny-thumbnail correlation (global alignment) and mean-pooled
XFeat descriptors (learned local appearance), the last reusing what ``profile_xfeat`` left in the
cache. A real backbone's embedding distance goes through ``profile_models``
(``model_embedding_dist``).
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from agentkit.tool import ToolContext
from tools.profilers import cache
from tools.profilers.base import NAN, ProfileResult, ProfilerTool, feature_output_model
from tools.profilers.images import PairImages, ProfileView
from tools.profilers.xfeat import XFeatFeatures

AppearanceOutput = feature_output_model("profile_appearance", "AppearanceOutput")


class AppearanceConfig(BaseModel):
    """Settings of :class:`AppearanceProfiler`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Long side of the images the histograms are computed on.
    long_side: int = Field(160, ge=32)
    # Hue x saturation bins of the colour histogram.
    hue_bins: int = Field(18, ge=2)
    saturation_bins: int = Field(8, ge=2)
    # Pixels darker than this (0-255 value channel) have meaningless hue and are left out.
    min_value: int = Field(25, ge=0, le=255)
    # Gist layout: cells per side and unsigned orientation bins per cell.
    gist_cells: int = Field(4, ge=1)
    gist_bins: int = Field(8, ge=2)
    # Thumbnail size (width, height) of the correlation feature.
    thumbnail_size: tuple[int, int] = (32, 24)


def cosine_distance(a: np.ndarray, b: np.ndarray) -> float:
    """1 - cos(a, b) in [0, 2] (round-off clipped); NaN when either vector is zero."""
    norms = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.clip(1.0 - float(a @ b) / norms, 0.0, 2.0)) if norms > 0 else NAN


def color_histogram(rgb: np.ndarray, config: AppearanceConfig) -> np.ndarray:
    """Normalised hue-saturation histogram (flattened) of an RGB image, dark pixels excluded."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    mask = (hsv[..., 2] >= config.min_value).astype(np.uint8)
    histogram = (
        cv2.calcHist(
            [hsv], [0, 1], mask, [config.hue_bins, config.saturation_bins], [0, 180, 0, 256]
        )
        .ravel()
        .astype(np.float64)
    )
    total = histogram.sum()
    return histogram / total if total > 0 else histogram


def gist_descriptor(gray: np.ndarray, config: AppearanceConfig) -> np.ndarray:
    """Magnitude-weighted unsigned gradient-orientation histograms over a coarse cell grid."""
    image = gray.astype(np.float32)
    magnitude, angle = cv2.cartToPolar(
        cv2.Sobel(image, cv2.CV_32F, 1, 0), cv2.Sobel(image, cv2.CV_32F, 0, 1)
    )
    bins = ((angle % np.pi) / np.pi * config.gist_bins).astype(int) % config.gist_bins
    height, width = gray.shape
    cells = config.gist_cells
    rows = np.minimum(np.arange(height) * cells // height, cells - 1)
    columns = np.minimum(np.arange(width) * cells // width, cells - 1)
    cell = rows[:, None] * cells + columns[None, :]
    index = (cell * config.gist_bins + bins).ravel()
    return np.bincount(index, weights=magnitude.ravel(), minlength=cells * cells * config.gist_bins)


def thumbnail_distance(view0: ProfileView, view1: ProfileView, size: tuple[int, int]) -> float:
    """1 - normalised cross-correlation of tiny gray thumbnails (NaN if either is flat)."""
    a, b = (
        cv2.resize(view.thumbnail(160, gray=True), size, interpolation=cv2.INTER_AREA)
        .astype(np.float64)
        .ravel()
        for view in (view0, view1)
    )
    a, b = a - a.mean(), b - b.mean()
    return cosine_distance(a, b)


class AppearanceProfiler(ProfilerTool):
    """Global appearance change: colour, gradient layout, thumbnail and pooled XFeat distances."""

    tool_name = "profile_appearance"
    output_model = AppearanceOutput
    requires = ("profile_xfeat",)

    def __init__(self, config: AppearanceConfig | None = None) -> None:
        super().__init__(
            "Global appearance change between the views: colour-histogram, "
            "gradient-layout, thumbnail and pooled-XFeat-descriptor distances."
        )
        self.config = config or AppearanceConfig()

    def compute(self, images: PairImages, ctx: ToolContext) -> ProfileResult:
        config = self.config
        view0, view1 = images.views
        colors = [
            color_histogram(view.thumbnail(config.long_side), config) for view in images.views
        ]
        gists = [
            gist_descriptor(view.thumbnail(config.long_side, gray=True), config)
            for view in images.views
        ]
        values = {
            "appearance_color_dist": 1.0 - float(np.sum(np.sqrt(colors[0] * colors[1])))
            if colors[0].sum() > 0 and colors[1].sum() > 0
            else NAN,
            "appearance_gist_dist": cosine_distance(gists[0], gists[1]),
            "appearance_thumbnail_dist": thumbnail_distance(view0, view1, config.thumbnail_size),
        }
        learned = ctx.cache.get(cache.XFEAT_FEATURES)
        message = ""
        if isinstance(learned, XFeatFeatures) and learned.source == images.source:
            values["appearance_xfeat_dist"] = learned.pooled_distance()
        else:
            message = "no XFeat features in the run cache: appearance_xfeat_dist is NaN"
        return ProfileResult(values, "ok", message)
