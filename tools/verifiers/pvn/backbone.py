"""Frozen backbones that turn a pair of views into per-view token grids for the PVN.

A backbone maps the pair's two images (at the profile resolution, 640 px long side, shared with
the profiling agent) to two token grids ``(C, rows, cols)``. It is frozen: its tokens are
computed ONCE per pair (cached on disk for training, in ``ctx.cache`` at run time) and every
candidate of the pair reuses them, so the PVN's per-candidate cost is only its blocks.

- :class:`XFeatBackbone` (default): the dense 64-D descriptor map and the reliability map of
  XFeat at 1/8 resolution, from the packaged weights the ``xfeat`` estimator loads (the same
  cached network instance), L2-normalised per location and average-pooled to the grid.
- :class:`Reloc3rBackbone` (optional): Reloc3r's encoder + decoder, a two-view network, from a
  user-supplied TorchScript export in a local weights folder; unavailable without it.

Backbones are registered by name in :data:`BACKBONES`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from tools.core.pose import scale_intrinsics
from tools.estimators.weights import WeightSpec, WeightsUnavailableError, locate_weights

DEFAULT_GRID: tuple[int, int] = (12, 16)
"""Token grid (rows, cols) per view: 192 tokens, ~40×40 px cells of a 640×480 image."""


def normalised_intrinsics(K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """K for image coordinates scaled to [-0.5, 0.5] on both axes (resolution-free).

    Args:
        K: 3×3 intrinsics in pixels of an image of ``size`` = (width, height).
    """
    width, height = size
    # With pixel centres at integers an image spans [-0.5, W - 0.5]; scale_intrinsics maps
    # u -> (u + 0.5) / W - 0.5, which is exactly [-0.5, 0.5].
    return scale_intrinsics(K, 1.0 / width, 1.0 / height)


@dataclass(frozen=True)
class PairTokens:
    """Backbone output for one pair.

    ``tokens``: (2, C, rows, cols) float32, view 0 then view 1; ``K_norm``: (2, 3, 3) float64
    intrinsics of each view in normalised image coordinates (see
    :func:`normalised_intrinsics`); ``backbone``: the name that produced them.
    """

    tokens: np.ndarray
    K_norm: np.ndarray
    backbone: str

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(".tmp.npz")
        np.savez_compressed(
            temporary,
            tokens=self.tokens.astype(np.float16),
            K_norm=self.K_norm,
            backbone=np.array(self.backbone),
        )
        temporary.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> PairTokens:
        with np.load(Path(path), allow_pickle=False) as data:
            return cls(data["tokens"].astype(np.float32), data["K_norm"], str(data["backbone"]))


class Backbone(ABC):
    """A frozen feature network producing :class:`PairTokens` from two RGB views."""

    name: ClassVar[str]

    def __init__(self, grid: tuple[int, int] = DEFAULT_GRID) -> None:
        self.grid = grid

    @property
    @abstractmethod
    def token_dim(self) -> int:
        """C, the channels of each token."""

    @abstractmethod
    def availability(self) -> tuple[bool, str]:
        """(available, reason) without loading anything."""

    @abstractmethod
    def setup(self) -> None:
        """Load the network once (idempotent). Raises WeightsUnavailableError."""

    @abstractmethod
    def pair_tokens(
        self, rgb0: np.ndarray, K0: np.ndarray, rgb1: np.ndarray, K1: np.ndarray
    ) -> PairTokens:
        """Tokens of both views.

        Args:
            rgb0, rgb1: (H, W, 3) uint8 RGB images.
            K0, K1: 3×3 intrinsics in pixels of those images.
        """


def _multiple_of(image: np.ndarray, K: np.ndarray, multiple: int) -> tuple[np.ndarray, np.ndarray]:
    """Resize so both sides are multiples of ``multiple`` (the network's stride), scaling K."""
    height, width = image.shape[:2]
    new_w = max(multiple, round(width / multiple) * multiple)
    new_h = max(multiple, round(height / multiple) * multiple)
    if (new_w, new_h) == (width, height):
        return image, np.asarray(K, dtype=np.float64)
    resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_AREA)
    return resized, scale_intrinsics(K, new_w / width, new_h / height)


class XFeatBackbone(Backbone):
    """XFeat's dense descriptor map (64-D) plus its reliability map, pooled to the grid.

    ``weights``: a checkpoint path or folder; None resolves the packaged ``xfeat.pt`` exactly as
    the ``xfeat`` estimator does (and shares its network instance through the model cache).
    """

    name = "xfeat"
    STRIDE = 8

    def __init__(self, grid: tuple[int, int] = DEFAULT_GRID, weights: str | None = None) -> None:
        super().__init__(grid)
        self.weights = weights
        self._net: Any = None

    @property
    def token_dim(self) -> int:
        return 65

    def availability(self) -> tuple[bool, str]:
        from tools.estimators.xfeat import XFEAT_WEIGHTS

        location = locate_weights(XFEAT_WEIGHTS, self.weights)
        return location.available, location.reason

    def setup(self) -> None:
        if self._net is not None:
            return
        from tools.estimators.xfeat import XFEAT_WEIGHTS, XFeatConfig, build_xfeat

        path = locate_weights(XFEAT_WEIGHTS, self.weights).resolve()
        self._net = build_xfeat(path, XFeatConfig().detection_threshold).net

    @torch.inference_mode()
    def view_tokens(self, rgb: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(65, rows, cols) tokens and the normalised K of one view."""
        self.setup()
        image, K_used = _multiple_of(rgb, K, self.STRIDE)
        tensor = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float()[None]
        feats, _, reliability = self._net(tensor / 255.0)
        # Unit descriptors, as XFeat matches them: pooling raw ones would weight cells by norm.
        pooled = torch.cat(
            [
                F.adaptive_avg_pool2d(F.normalize(feats, dim=1), self.grid),
                F.adaptive_avg_pool2d(reliability, self.grid),
            ],
            dim=1,
        )
        size = (image.shape[1], image.shape[0])
        return pooled[0].float().numpy(), normalised_intrinsics(K_used, size)

    def pair_tokens(
        self, rgb0: np.ndarray, K0: np.ndarray, rgb1: np.ndarray, K1: np.ndarray
    ) -> PairTokens:
        t0, k0 = self.view_tokens(rgb0, K0)
        t1, k1 = self.view_tokens(rgb1, K1)
        return PairTokens(np.stack([t0, t1]), np.stack([k0, k1]), self.name)


RELOC3R_WEIGHTS = WeightSpec(filename="reloc3r_backbone.ts", licence="see Reloc3r")
"""A TorchScript export of Reloc3r's ViT encoder + decoder (not shipped: supply your own)."""


class Reloc3rBackbone(Backbone):
    """Reloc3r's two-view encoder + decoder as the PVN backbone (the paper's choice).

    Contract of the TorchScript file ``reloc3r_backbone.ts`` (looked for at ``weights``, else in
    ``$POSEAGENT_WEIGHTS``): ``forward(img0, img1)`` takes two (1, 3, 512, 384|512) float
    images in [0, 1] and returns the decoder tokens of each view, two (1, N, C) tensors on a
    row-major patch grid of ``N = (H/16) (W/16)``. Export it from the Reloc3r repository with
    ``torch.jit.trace`` on the model's ``_encode_symmetrized`` + ``_decoder`` (its weights are
    not redistributable here). Tokens are pooled to the PVN grid like XFeat's.
    """

    name = "reloc3r"
    INPUT_SIZE = (384, 512)  # (height, width) Reloc3r-512 works at
    PATCH = 16

    def __init__(
        self, grid: tuple[int, int] = DEFAULT_GRID, weights: str | None = None, token_dim: int = 768
    ) -> None:
        super().__init__(grid)
        self.weights = weights
        self._token_dim = token_dim
        self._net: Any = None

    @property
    def token_dim(self) -> int:
        return self._token_dim

    def availability(self) -> tuple[bool, str]:
        location = locate_weights(RELOC3R_WEIGHTS, self.weights)
        return location.path is not None, location.reason

    def setup(self) -> None:
        if self._net is not None:
            return
        location = locate_weights(RELOC3R_WEIGHTS, self.weights)
        if location.path is None:
            raise WeightsUnavailableError(f"Reloc3r backbone: {location.reason}")
        try:
            self._net = torch.jit.load(str(location.path), map_location="cpu").eval()
        except Exception as e:  # torch raises many types for foreign or truncated files
            raise WeightsUnavailableError(
                f"cannot load Reloc3r backbone {location.path}: {type(e).__name__}: {e}"
            ) from e

    @torch.inference_mode()
    def pair_tokens(
        self, rgb0: np.ndarray, K0: np.ndarray, rgb1: np.ndarray, K1: np.ndarray
    ) -> PairTokens:
        self.setup()
        height, width = self.INPUT_SIZE
        tensors, Ks = [], []
        for rgb, K in ((rgb0, K0), (rgb1, K1)):
            h, w = rgb.shape[:2]
            resized = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
            tensors.append(torch.from_numpy(resized).permute(2, 0, 1).float()[None] / 255.0)
            Ks.append(
                normalised_intrinsics(scale_intrinsics(K, width / w, height / h), (width, height))
            )
        out0, out1 = self._net(tensors[0], tensors[1])
        rows, cols = height // self.PATCH, width // self.PATCH
        grids = []
        for out in (out0, out1):
            grid = out[0].T.reshape(-1, rows, cols)[None].float()
            grids.append(F.adaptive_avg_pool2d(grid, self.grid)[0].numpy())
        return PairTokens(np.stack(grids), np.stack(Ks), self.name)


BACKBONES: dict[str, Callable[..., Backbone]] = {
    XFeatBackbone.name: XFeatBackbone,
    Reloc3rBackbone.name: Reloc3rBackbone,
}


def create_backbone(name: str, **options: Any) -> Backbone:
    """A backbone by name; an unknown name fails with the list of known ones."""
    try:
        factory = BACKBONES[name]
    except KeyError:
        raise ValueError(f"unknown backbone '{name}' (known: {', '.join(BACKBONES)})") from None
    return factory(**options)
