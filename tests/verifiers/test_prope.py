"""PRoPE's defining property: attention depends only on the cameras' relative transform."""

from __future__ import annotations

import pytest
import torch

from tools.verifiers.pvn.prope import (
    ViewGeometry,
    projective_matrices,
    prope_attention,
    prope_logits,
    rope_angles,
)


def _random_rigid(generator: torch.Generator, count: int) -> torch.Tensor:
    Q, _ = torch.linalg.qr(torch.randn(count, 3, 3, generator=generator, dtype=torch.float64))
    Q = Q * torch.sign(torch.linalg.det(Q))[:, None, None]
    T = torch.eye(4, dtype=torch.float64).repeat(count, 1, 1)
    T[:, :3, :3] = Q
    T[:, :3, 3] = torch.randn(count, 3, generator=generator, dtype=torch.float64)
    return T


def _random_K(generator: torch.Generator, count: int) -> torch.Tensor:
    K = torch.eye(3, dtype=torch.float64).repeat(count, 1, 1)
    K[:, 0, 0] = 0.5 + torch.rand(count, generator=generator, dtype=torch.float64)
    K[:, 1, 1] = 0.5 + torch.rand(count, generator=generator, dtype=torch.float64)
    K[:, 0, 1] = 0.05 * torch.randn(count, generator=generator, dtype=torch.float64)
    K[:, :2, 2] = torch.rand(count, 2, generator=generator, dtype=torch.float64) - 0.5
    return K


def _geometries(
    K: torch.Tensor, cam_from_world: torch.Tensor, angles_q: torch.Tensor, angles_k: torch.Tensor
) -> tuple[ViewGeometry, ViewGeometry]:
    P, P_inv = projective_matrices(K, cam_from_world)
    return (
        ViewGeometry(P[0][None, None], P_inv[0][None, None], angles_q[None]),
        ViewGeometry(P[1][None, None], P_inv[1][None, None], angles_k[None]),
    )


@pytest.mark.parametrize("seed", range(5))
def test_logits_and_outputs_are_unchanged_by_a_common_rigid_motion(seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    K = _random_K(g, 2)
    cams = _random_rigid(g, 2)  # cam_from_world of view i (query side) and view j (key side)
    motion = _random_rigid(g, 1)[0]  # a change of world frame
    q = torch.randn(1, 3, 7, 32, generator=g, dtype=torch.float64)
    k = torch.randn(1, 3, 9, 32, generator=g, dtype=torch.float64)
    v = torch.randn(1, 3, 9, 32, generator=g, dtype=torch.float64)
    angles_q = rope_angles(torch.rand(7, 2, generator=g, dtype=torch.float64) * 12, 16)
    angles_k = rope_angles(torch.rand(9, 2, generator=g, dtype=torch.float64) * 12, 16)

    before = _geometries(K, cams, angles_q, angles_k)
    after = _geometries(K, cams @ motion, angles_q, angles_k)
    logits = prope_logits(q, k, *before)
    assert torch.allclose(logits, prope_logits(q, k, *after), atol=1e-9, rtol=1e-9)
    out = prope_attention(q, k, v, *before)
    assert torch.allclose(out, prope_attention(q, k, v, *after), atol=1e-9, rtol=1e-9)

    # Moving only one camera changes what attends to what.
    moved = torch.stack([cams[0], cams[1] @ motion])
    assert not torch.allclose(
        logits, prope_logits(q, k, *_geometries(K, moved, angles_q, angles_k)), atol=1e-3
    )


def test_rope_half_depends_only_on_position_differences() -> None:
    g = torch.Generator().manual_seed(0)
    K = _random_K(g, 2)
    cams = _random_rigid(g, 2)
    q = torch.randn(1, 1, 5, 16, generator=g, dtype=torch.float64)
    k = torch.randn(1, 1, 6, 16, generator=g, dtype=torch.float64)
    positions_q = torch.rand(5, 2, generator=g, dtype=torch.float64) * 10
    positions_k = torch.rand(6, 2, generator=g, dtype=torch.float64) * 10
    shift = torch.tensor([[3.0, -2.0]], dtype=torch.float64)
    base = prope_logits(
        q, k, *_geometries(K, cams, rope_angles(positions_q, 8), rope_angles(positions_k, 8))
    )
    shifted = prope_logits(
        q,
        k,
        *_geometries(
            K, cams, rope_angles(positions_q + shift, 8), rope_angles(positions_k + shift, 8)
        ),
    )
    assert torch.allclose(base, shifted, atol=1e-9)


def test_same_view_shortcut_is_exact() -> None:
    g = torch.Generator().manual_seed(1)
    K = _random_K(g, 1)
    cam = _random_rigid(g, 1)
    P, P_inv = projective_matrices(K, cam)
    angles = rope_angles(torch.rand(6, 2, generator=g, dtype=torch.float64) * 5, 16)
    view = ViewGeometry(P[:, None], P_inv[:, None], angles[None])
    x = torch.randn(3, 1, 2, 6, 32, generator=g, dtype=torch.float64)
    full = prope_attention(x[0], x[1], x[2], view, view)
    short = prope_attention(x[0], x[1], x[2], view, view, same_view=True)
    assert torch.allclose(full, short, atol=1e-9)
