"""PRoPE: projective positional encoding of attention between camera views (Li et al., 2025).

Each view ``i`` has a projective matrix ``P_i = lift(K_i) T_i`` (4×4), where ``T_i`` is the
view's ``cam_from_world`` and ``lift(K) = [[K, 0], [0, 1]]``. On the first half of each
attention head's dimensions (taken as 4-vectors), queries of view ``i`` are multiplied by
``P_i^T``, keys and values of view ``j`` by ``P_j^{-1}``, and the attention output of view
``i`` by ``P_i``. A logit then reads ``q^T P_i P_j^{-1} k`` and an output
``sum_j a_ij P_i P_j^{-1} v_j``: only the RELATIVE projective transform
``P_i P_j^{-1} = lift(K_i) (cam_i_from_cam_j) lift(K_j)^{-1}`` enters, so attention is unchanged
when every camera moves by the same rigid transform (the world frame is arbitrary).

The other half carries 2D RoPE over patch coordinates (x on one quarter, y on the other), in the
same "transform q, k, v, o" form: ``q -> rot(-θ_i) q``, ``k, v -> rot(-θ_j) k``,
``o -> rot(θ_i) o``, so logits depend on ``θ_i - θ_j`` only.

For the PVN, view 0 is the world (``T_0 = I``) and view 1 sits at the candidate
``cam1_from_cam0``; intrinsics are normalised by the image size
(:func:`tools.verifiers.pvn.backbone.normalised_intrinsics`).

Shapes: ``B`` batch, ``H`` heads, ``N`` tokens, ``D`` head dims (a multiple of 8: ``D/2`` for the
projective half in 4-blocks, ``D/2`` for RoPE in (x, y) pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


def lift_intrinsics(K: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) K → (..., 4, 4) ``[[K, 0], [0, 1]]``."""
    lifted = torch.zeros((*K.shape[:-2], 4, 4), dtype=K.dtype, device=K.device)
    lifted[..., :3, :3] = K
    lifted[..., 3, 3] = 1.0
    return lifted


def projective_matrices(
    K: torch.Tensor, cam_from_world: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``P = lift(K) T`` and its inverse, computed in closed form (no general 4×4 inverse).

    Args:
        K: (..., 3, 3) intrinsics (normalised image coordinates).
        cam_from_world: (..., 4, 4) rigid transforms.

    Returns:
        (P, P_inv): (..., 4, 4) each.
    """
    P = lift_intrinsics(K) @ cam_from_world
    R = cam_from_world[..., :3, :3]
    t = cam_from_world[..., :3, 3:]
    T_inv = torch.zeros_like(cam_from_world)
    T_inv[..., :3, :3] = R.transpose(-1, -2)
    T_inv[..., :3, 3:] = -R.transpose(-1, -2) @ t
    T_inv[..., 3, 3] = 1.0
    P_inv = T_inv @ lift_intrinsics(torch.linalg.inv(K))
    return P, P_inv


def apply_blocks(x: torch.Tensor, M: torch.Tensor) -> torch.Tensor:
    """Multiply every 4-block of ``x`` by ``M``.

    Args:
        x: (B, H, N, D4) with D4 a multiple of 4.
        M: (B, 1, 4, 4) one matrix per batch item (all tokens of one view), or (B, N, 4, 4)
            per token.
    """
    B, H, N, D4 = x.shape
    if M.shape[1] == 1:
        # One matrix per item: a single batched matmul over all heads, tokens and blocks.
        flat = x.reshape(B, H * N * D4 // 4, 4) @ M[:, 0].transpose(-1, -2)
        return flat.reshape(B, H, N, D4)
    blocks = x.reshape(B, H, N, D4 // 4, 4)
    out = torch.einsum("bnij,bhnkj->bhnki", M.expand(B, N, 4, 4), blocks)
    return out.reshape(B, H, N, D4)


def rope_angles(positions: torch.Tensor, dims: int, base: float = 100.0) -> torch.Tensor:
    """Angles of 2D RoPE: (N, 2) (x, y) positions → (N, dims / 2) angles.

    The first ``dims / 4`` angles rotate x-pairs, the rest y-pairs, with frequencies
    ``base^(-k / (dims / 4))``; a token at (0, 0) (the registers) is left unrotated.
    """
    if dims % 4:
        raise ValueError(f"RoPE dims must be a multiple of 4, got {dims}")
    quarter = dims // 4
    frequencies = base ** (-torch.arange(quarter, dtype=positions.dtype) / quarter)
    angles_x = positions[:, :1] * frequencies
    angles_y = positions[:, 1:2] * frequencies
    return torch.cat([angles_x, angles_y], dim=-1)


def rotate_pairs(x: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Rotate pairs of ``x`` (B, H, N, Dr) by ``angles`` (B or 1, N, Dr / 2).

    Pair ``k`` is ``(x[..., k], x[..., k + Dr/2])`` ("rotate-half" layout): the same rotation
    as interleaved pairs up to a fixed permutation of dims, without strided gathers.
    """
    half = x.shape[-1] // 2
    cos, sin = torch.cos(angles)[:, None], torch.sin(angles)[:, None]
    first, second = x[..., :half], x[..., half:]
    return torch.cat([first * cos - second * sin, first * sin + second * cos], dim=-1)


@dataclass(frozen=True)
class ViewGeometry:
    """Per-token encodings of the tokens on one side of an attention call.

    ``P``/``P_inv``: (B, 1, 4, 4) projective matrix of the tokens' view (or (B, N, 4, 4) per
    token); ``angles``: (1 or B, N, Dr / 2) RoPE angles.
    """

    P: torch.Tensor
    P_inv: torch.Tensor
    angles: torch.Tensor


def prope_transform_qkv(
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    query: ViewGeometry,
    key: ViewGeometry,
    *,
    projective: bool = True,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Queries by ``P_i^T`` / ``rot(-θ_i)``, keys and values by ``P_j^{-1}`` / ``rot(-θ_j)``.

    ``projective=False`` skips the projective half: exact when queries and keys come from the
    same view (``P_i P_i^{-1} = I``), which within-view attention uses to save the work.

    Args:
        q: (B, H, Nq, D); k, v: (B, H, Nk, D).
    """
    half = q.shape[-1] // 2
    qp, qr = q[..., :half], q[..., half:]
    kp, kr = k[..., :half], k[..., half:]
    vp, vr = v[..., :half], v[..., half:]
    if projective:
        qp = apply_blocks(qp, query.P.transpose(-1, -2))
        kp = apply_blocks(kp, key.P_inv)
        vp = apply_blocks(vp, key.P_inv)
    q_out = torch.cat([qp, rotate_pairs(qr, -query.angles)], dim=-1)
    k_out = torch.cat([kp, rotate_pairs(kr, -key.angles)], dim=-1)
    v_out = torch.cat([vp, rotate_pairs(vr, -key.angles)], dim=-1)
    return q_out, k_out, v_out


def prope_transform_output(
    o: torch.Tensor, query: ViewGeometry, *, projective: bool = True
) -> torch.Tensor:
    """Attention output of view ``i`` by ``P_i`` / ``rot(θ_i)`` (undoing the query frame)."""
    half = o.shape[-1] // 2
    op = apply_blocks(o[..., :half], query.P) if projective else o[..., :half]
    return torch.cat([op, rotate_pairs(o[..., half:], query.angles)], dim=-1)


def prope_attention(
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    query: ViewGeometry,
    key: ViewGeometry,
    *,
    same_view: bool = False,
) -> torch.Tensor:
    """Scaled dot-product attention with PRoPE; (B, H, Nq, D) out.

    ``same_view``: queries and keys belong to one view (within-view attention), so the
    projective half cancels exactly and is skipped.
    """
    projective = not same_view
    q_t, k_t, v_t = prope_transform_qkv(q, k, v, query, key, projective=projective)
    out = F.scaled_dot_product_attention(q_t, k_t, v_t)
    return prope_transform_output(out, query, projective=projective)


def prope_logits(
    q: torch.Tensor, k: torch.Tensor, query: ViewGeometry, key: ViewGeometry
) -> torch.Tensor:
    """(B, H, Nq, Nk) pre-softmax logits (unscaled) under PRoPE: for tests and inspection."""
    q_t, k_t, _ = prope_transform_qkv(q, k, k, query, key)
    return q_t @ k_t.transpose(-1, -2)
