"""Process-wide model cache and tensor conversion shared by the learned estimators.

A network is built once per (architecture, checkpoint path) and reused by every estimator
instance in the process, so two registry entries of one method (e.g. ALIKED+LightGlue at 640
and 1024 px) share weights in memory and a table build does not reload per pair.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch

from tools.estimators.weights import WeightsUnavailableError

ModelT = TypeVar("ModelT")

_CACHE: dict[tuple[Hashable, ...], Any] = {}
_LOCK = threading.Lock()


def cached_model(key: tuple[Hashable, ...], build: Callable[[], ModelT]) -> ModelT:
    """Return the model cached under ``key``, building it with ``build()`` the first time."""
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = build()
        model: ModelT = _CACHE[key]
        return model


def clear_model_cache() -> None:
    """Drop every cached model (tests; freeing memory between benchmark runs)."""
    with _LOCK:
        _CACHE.clear()


def load_checkpoint(path: Path) -> dict[str, Any]:
    """``torch.load`` a checkpoint on the CPU with ``weights_only=True`` (no pickled code runs).

    Raises:
        WeightsUnavailableError: the file is unreadable or not a dict of tensors.
    """
    try:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for truncated or foreign files
        raise WeightsUnavailableError(
            f"cannot read checkpoint {path}: {type(e).__name__}: {e}"
        ) from e
    if not isinstance(state, dict):
        raise WeightsUnavailableError(
            f"checkpoint {path} holds a {type(state).__name__}, expected a state dict"
        )
    return state


def load_into(module: torch.nn.Module, state_dict: dict[str, Any], path: Path) -> None:
    """Load ``state_dict`` into ``module`` requiring every learned parameter to be present.

    Buffers that a module derives at construction (e.g. LightGlue's confidence thresholds) may be
    missing, and stale extra keys are ignored; a missing parameter means the checkpoint belongs
    to another architecture, which would silently run half-random weights.
    """
    try:
        result = module.load_state_dict(state_dict, strict=False)
    except RuntimeError as e:  # shape mismatches
        raise WeightsUnavailableError(
            f"checkpoint {path} does not fit {type(module).__name__}: {e}"
        ) from e
    parameters = dict(module.named_parameters())
    missing = [key for key in result.missing_keys if key in parameters]
    if missing:
        raise WeightsUnavailableError(
            f"checkpoint {path} lacks {len(missing)} parameters of {type(module).__name__} "
            f"(first: {missing[0]})"
        )
    module.eval()


def image_to_tensor(image_rgb: np.ndarray) -> torch.Tensor:
    """HxWx3 uint8 RGB → (1, 3, H, W) float32 in [0, 1]."""
    tensor = torch.from_numpy(np.ascontiguousarray(image_rgb)).permute(2, 0, 1).float() / 255.0
    return tensor[None]


def gray_to_tensor(image_rgb: np.ndarray) -> torch.Tensor:
    """HxWx3 uint8 RGB → (1, 1, H, W) float32 luminance in [0, 1] (ITU-R BT.601 weights)."""
    weights = np.array([0.299, 0.587, 0.114], dtype=np.float32)
    gray = image_rgb.astype(np.float32) @ weights / 255.0
    return torch.from_numpy(np.ascontiguousarray(gray))[None, None]


def mutual_nearest_neighbours(
    descriptors0: torch.Tensor, descriptors1: torch.Tensor, min_similarity: float = -1.0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mutual nearest neighbours of L2-normalised descriptors by cosine similarity.

    Args:
        descriptors0: (N0, D) unit descriptors of image 0.
        descriptors1: (N1, D) unit descriptors of image 1.
        min_similarity: a match must exceed this cosine similarity (-1 keeps all mutual pairs).

    Returns:
        (idx0, idx1, similarity): (M,) indices into each set and the (M,) cosine similarities.
    """
    if len(descriptors0) == 0 or len(descriptors1) == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty, torch.zeros(0)
    similarity = descriptors0 @ descriptors1.T
    best01 = similarity.argmax(dim=1)
    best10 = similarity.argmax(dim=0)
    idx0 = torch.arange(len(descriptors0))
    keep = best10[best01] == idx0
    values = similarity[idx0, best01]
    keep &= values > min_similarity
    return idx0[keep], best01[keep], values[keep]
