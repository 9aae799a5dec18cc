"""The Pose Verification Network (DESIGN.md): PRoPE-conditioned transformer blocks over frozen
backbone tokens, register tokens, two Softplus heads for ``ê_R`` and ``ê_t`` in degrees.

Input per candidate: the pair's backbone tokens ``(2, N, C)`` (view 0, view 1; N = rows × cols
patches), both views' normalised intrinsics and the candidate ``cam1_from_cam0``. View 0 is the
world frame (``T_0 = I``), view 1 sits at the candidate (``T_1 = cam1_from_cam0``, translation
scaled to unit length: only its direction is known). Blocks alternate within-view self-attention
and cross-view attention, both with PRoPE: a wrong candidate pose makes view 1's tokens attend
through the wrong relative projective transform, which is what the heads learn to measure.

Checkpoints (:func:`save_pvn` / :func:`load_pvn`) hold the config, the state dict and metadata
in one ``torch.save`` file that loads with ``weights_only=True``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field
from torch import nn

from tools.verifiers.pvn.prope import (
    ViewGeometry,
    projective_matrices,
    prope_attention,
    rope_angles,
)

PVN_FORMAT = "poseagent-pvn/1"


class PVNConfig(BaseModel):
    """Architecture of the PVN (the backbone decides ``token_dim`` and ``grid``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Which backbone's tokens the network reads (tools.verifiers.pvn.backbone.BACKBONES).
    backbone: str = "xfeat"
    # Channels of a backbone token (XFeat: 64 descriptor dims + 1 reliability).
    token_dim: int = Field(65, ge=1)
    # Token grid (rows, cols) per view.
    grid: tuple[int, int] = (12, 16)
    # Width of the trainable blocks; heads split it (head dims must be a multiple of 8).
    dim: int = Field(64, ge=8)
    heads: int = Field(2, ge=1)
    # Transformer blocks, alternating self (within view) and cross (between views).
    blocks: int = Field(6, ge=1)
    mlp_ratio: float = Field(2.0, gt=0)
    # Learnable register tokens prepended to each view's tokens; the heads read them.
    registers: int = Field(4, ge=1)
    # RoPE frequency base over patch coordinates.
    rope_base: float = Field(100.0, gt=1)
    # Initial prediction (degrees) before training: the heads' bias starts there.
    initial_error_deg: float = Field(3.0, gt=0)

    @property
    def head_dim(self) -> int:
        return self.dim // self.heads


class PVNAttention(nn.Module):
    """Multi-head attention from tokens ``x`` to tokens ``y`` with PRoPE."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        if dim % heads or (dim // heads) % 8:
            raise ValueError(f"dim {dim} / heads {heads} must give head dims divisible by 8")
        self.heads = heads
        self.to_q = nn.Linear(dim, dim)
        self.to_kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def forward(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        query: ViewGeometry,
        key: ViewGeometry,
        same_view: bool,
    ) -> torch.Tensor:
        """x: (B, Nq, dim) queries' tokens; y: (B, Nk, dim) keys' tokens → (B, Nq, dim)."""
        B, Nq, dim = x.shape
        q = self.to_q(x).reshape(B, Nq, self.heads, -1).transpose(1, 2)
        k, v = self.to_kv(y).reshape(B, y.shape[1], 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        out = prope_attention(q, k, v, query, key, same_view=same_view)
        return self.out(out.transpose(1, 2).reshape(B, Nq, dim))


class PVNBlock(nn.Module):
    """Pre-norm transformer block; ``cross`` attends to the other view, else to its own."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, cross: bool) -> None:
        super().__init__()
        self.cross = cross
        self.norm1 = nn.LayerNorm(dim)
        self.attention = PVNAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor, own: ViewGeometry, other: ViewGeometry) -> torch.Tensor:
        """x: (2B, N, dim), views stacked as [view 0 of each candidate; view 1 of each]."""
        h = self.norm1(x)
        if self.cross:
            # Swap the two halves of the batch: view 0 queries view 1's tokens and vice versa.
            half = x.shape[0] // 2
            y = torch.cat([h[half:], h[:half]], dim=0)
            x = x + self.attention(h, y, own, other, same_view=False)
        else:
            x = x + self.attention(h, h, own, own, same_view=True)
        return x + self.mlp(self.norm2(x))


def _inverse_softplus(value: float) -> float:
    return value + math.log(-math.expm1(-value))


class PoseVerificationNetwork(nn.Module):
    """(ê_R, ê_t) = PVN(tokens, K_norm, cam1_from_cam0), degrees, non-negative (Softplus)."""

    def __init__(self, config: PVNConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or PVNConfig()
        self.embed = nn.Sequential(
            nn.Linear(config.token_dim, config.dim), nn.LayerNorm(config.dim)
        )
        self.registers = nn.Parameter(torch.randn(2, config.registers, config.dim) * 0.02)
        self.blocks = nn.ModuleList(
            PVNBlock(config.dim, config.heads, config.mlp_ratio, cross=index % 2 == 1)
            for index in range(config.blocks)
        )
        self.norm = nn.LayerNorm(2 * config.dim)
        self.head_R = self._head(config)
        self.head_t = self._head(config)
        rows, cols = config.grid
        ys, xs = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
        # Patches from (1, 1): registers sit at (0, 0), i.e. RoPE leaves them unrotated.
        patches = torch.stack([xs.flatten(), ys.flatten()], dim=-1).float() + 1.0
        positions = torch.cat([torch.zeros(config.registers, 2), patches])
        self.register_buffer(
            "angles",
            rope_angles(positions, config.head_dim // 2, config.rope_base),
            persistent=False,
        )

    @staticmethod
    def _head(config: PVNConfig) -> nn.Sequential:
        head = nn.Sequential(
            nn.Linear(2 * config.dim, config.dim), nn.GELU(), nn.Linear(config.dim, 1)
        )
        last = head[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.constant_(last.bias, _inverse_softplus(config.initial_error_deg))
        return head

    def geometry(
        self, K_norm: torch.Tensor, cam1_from_cam0: torch.Tensor
    ) -> tuple[ViewGeometry, ViewGeometry]:
        """PRoPE encodings of the stacked views: (own, other) for (2B, ...) token batches.

        Args:
            K_norm: (B, 2, 3, 3) normalised intrinsics of view 0 and view 1.
            cam1_from_cam0: (B, 4, 4) candidate poses (any translation scale).
        """
        B = cam1_from_cam0.shape[0]
        pose = cam1_from_cam0.clone()
        norm = pose[:, :3, 3].norm(dim=-1, keepdim=True).clamp_min(1e-9)
        pose[:, :3, 3] = pose[:, :3, 3] / norm
        identity = torch.eye(4, dtype=pose.dtype, device=pose.device).expand(B, 4, 4)
        T = torch.cat([identity, pose], dim=0)  # (2B, 4, 4): view 0 block, then view 1 block
        K = torch.cat([K_norm[:, 0], K_norm[:, 1]], dim=0)
        P, P_inv = projective_matrices(K, T)
        swapped = torch.cat([P[B:], P[:B]]), torch.cat([P_inv[B:], P_inv[:B]])
        angles = self.get_buffer("angles")[None]
        own = ViewGeometry(P[:, None], P_inv[:, None], angles)
        other = ViewGeometry(swapped[0][:, None], swapped[1][:, None], angles)
        return own, other

    def forward(
        self, tokens: torch.Tensor, K_norm: torch.Tensor, cam1_from_cam0: torch.Tensor
    ) -> torch.Tensor:
        """Predicted errors.

        Args:
            tokens: (B, 2, N, C) backbone tokens of view 0 and view 1.
            K_norm: (B, 2, 3, 3) normalised intrinsics.
            cam1_from_cam0: (B, 4, 4) candidate poses.

        Returns:
            (B, 2): ê_R, ê_t in degrees.
        """
        B = tokens.shape[0]
        x = self.embed(tokens)  # (B, 2, N, dim)
        registers = self.registers[None].expand(B, -1, -1, -1)
        x = torch.cat([registers, x], dim=2)
        x = torch.cat([x[:, 0], x[:, 1]], dim=0)  # (2B, R + N, dim)
        own, other = self.geometry(K_norm.to(x.dtype), cam1_from_cam0.to(x.dtype))
        for block in self.blocks:
            x = block(x, own, other)
        R = self.config.registers
        pooled = torch.cat([x[:B, :R].mean(dim=1), x[B:, :R].mean(dim=1)], dim=-1)
        pooled = self.norm(pooled)
        return torch.cat([F.softplus(self.head_R(pooled)), F.softplus(self.head_t(pooled))], dim=-1)


def pvn_loss(
    predicted: torch.Tensor, e_R: torch.Tensor, e_t: torch.Tensor, lambda_t: float = 1.0
) -> torch.Tensor:
    """``|log(1+ê_R) − log(1+e_R)| + λ_t |log(1+ê_t) − log(1+e_t)|``, mean over the batch.

    Args:
        predicted: (B, 2) ê_R, ê_t degrees; e_R, e_t: (B,) true errors, degrees.
    """
    loss_R = (torch.log1p(predicted[:, 0]) - torch.log1p(e_R)).abs()
    loss_t = (torch.log1p(predicted[:, 1]) - torch.log1p(e_t)).abs()
    return (loss_R + lambda_t * loss_t).mean()


def save_pvn(
    path: str | Path, model: PoseVerificationNetwork, meta: dict[str, Any] | None = None
) -> None:
    """Write config + weights + metadata (plain types only) to ``path``, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": PVN_FORMAT,
        "config": model.config.model_dump(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": meta or {},
    }
    temporary = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, temporary)
    temporary.replace(path)


def load_pvn(path: str | Path) -> tuple[PoseVerificationNetwork, dict[str, Any]]:
    """Read a checkpoint written by :func:`save_pvn` (``weights_only``: no pickled code runs).

    Raises:
        tools.verifiers.geometric.ModelUnavailableError: missing file, other format, or
            weights that do not fit the stored config.
    """
    from tools.verifiers.geometric import ModelUnavailableError

    path = Path(path)
    if not path.is_file():
        raise ModelUnavailableError(
            f"PVN checkpoint not found: {path} (train one with 'poseagent verify train "
            "--verifier pvn')"
        )
    try:
        payload = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for truncated or foreign files
        raise ModelUnavailableError(f"cannot read {path}: {type(e).__name__}: {e}") from e
    if not isinstance(payload, dict) or payload.get("format") != PVN_FORMAT:
        raise ModelUnavailableError(f"{path} is not a {PVN_FORMAT} checkpoint")
    model = PoseVerificationNetwork(PVNConfig.model_validate(payload["config"]))
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as e:
        raise ModelUnavailableError(f"{path} does not fit its config: {e}") from e
    return model.eval(), dict(payload.get("meta", {}))
