"""The PVN: it learns on a tiny synthetic batch, checkpoints round-trip, the tool runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from agentkit.tool import ToolContext
from poseagent.verification.augment import perturb_rotation
from poseagent.verification.pvn_training import (
    PVNData,
    PVNTrainConfig,
    RunDirError,
    split_groups,
    train_pvn,
)
from tools.core.candidate import PoseCandidate
from tools.core.dataset import load_dataset
from tools.core.pose import RelativePose
from tools.verifiers.geometric import ModelUnavailableError, packaged_model_path
from tools.verifiers.pvn.backbone import Reloc3rBackbone, XFeatBackbone, create_backbone
from tools.verifiers.pvn.model import (
    PoseVerificationNetwork,
    PVNConfig,
    load_pvn,
    pvn_loss,
    save_pvn,
)
from tools.verifiers.pvn.verifier import PVNVerifierTool

TINY = PVNConfig(dim=32, heads=2, blocks=2, registers=2, grid=(3, 4), token_dim=8)


def _batch(count: int, generator: torch.Generator) -> tuple[torch.Tensor, ...]:
    tokens = torch.randn(count, 2, 12, 8, generator=generator)
    K = torch.eye(3).repeat(count, 2, 1, 1)
    K[:, :, 0, 0] = K[:, :, 1, 1] = 0.8
    poses = torch.eye(4).repeat(count, 1, 1)
    angles = torch.rand(count, generator=generator) * 0.5
    poses[:, 0, 0] = poses[:, 1, 1] = torch.cos(angles)
    poses[:, 0, 1], poses[:, 1, 0] = -torch.sin(angles), torch.sin(angles)
    poses[:, :3, 3] = torch.randn(count, 3, generator=generator)
    # Targets the network can read from its inputs: the rotation angle and a token statistic.
    e_R = torch.rad2deg(angles) * 4
    e_t = tokens[:, 1, :, 0].mean(dim=1).abs() * 30
    return tokens, K, poses, e_R, e_t


def test_network_outputs_non_negative_degrees_of_the_right_shape() -> None:
    model = PoseVerificationNetwork(TINY)
    tokens, K, poses, *_ = _batch(3, torch.Generator().manual_seed(0))
    out = model(tokens, K, poses)
    assert out.shape == (3, 2) and torch.all(out >= 0)
    assert torch.allclose(out, torch.full_like(out, TINY.initial_error_deg), atol=1e-4)


def test_loss_falls_on_a_tiny_synthetic_batch() -> None:
    torch.manual_seed(0)
    model = PoseVerificationNetwork(TINY)
    batch = _batch(12, torch.Generator().manual_seed(1))
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.1)
    losses = []
    for _ in range(40):
        loss = pvn_loss(model(*batch[:3]), batch[3], batch[4])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_checkpoint_round_trips_through_the_loading_path(tmp_path: Path) -> None:
    torch.manual_seed(3)
    model = PoseVerificationNetwork(TINY).eval()
    with torch.no_grad():
        # The heads start at zero weights (a constant output); randomise every parameter so
        # equal outputs really mean equal weights.
        for parameter in model.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.1)
    path = tmp_path / "pvn.pt"
    save_pvn(path, model, {"version": "test"})
    loaded, meta = load_pvn(path)
    assert meta == {"version": "test"} and loaded.config == TINY
    batch = _batch(2, torch.Generator().manual_seed(2))
    with torch.no_grad():
        expected = model(*batch[:3])
        assert torch.allclose(expected, loaded(*batch[:3]))
        assert not torch.allclose(
            expected[:, 0], torch.full_like(expected[:, 0], TINY.initial_error_deg)
        )
    with pytest.raises(ModelUnavailableError, match="not found"):
        load_pvn(tmp_path / "absent.pt")
    (tmp_path / "foreign.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelUnavailableError, match="cannot read"):
        load_pvn(tmp_path / "foreign.pt")


def test_reloc3r_backbone_reports_unavailable_without_weights(tmp_path: Path) -> None:
    backbone = create_backbone("reloc3r", weights=str(tmp_path))
    assert isinstance(backbone, Reloc3rBackbone)
    available, reason = backbone.availability()
    assert not available and "reloc3r_backbone.ts" in reason
    with pytest.raises(ValueError, match="known: xfeat, reloc3r"):
        create_backbone("dinov9")


def _sample_candidate(sample_dir: Path, degrees: float) -> tuple[dict[str, object], object]:
    pair = load_dataset(sample_dir).pairs[0]
    assert pair.cam1_from_cam0 is not None
    truth = pair.cam1_from_cam0
    R = (
        perturb_rotation(truth.rotation, degrees, np.random.default_rng(0))
        if degrees
        else truth.rotation
    )
    candidate = PoseCandidate(
        estimator="xfeat", status="ok", cam1_from_cam0=RelativePose.from_Rt(R, truth.translation)
    )
    return {
        "image0": str(pair.image0),
        "image1": str(pair.image1),
        "K0": pair.K0,
        "K1": pair.K1,
        "candidate": candidate.model_dump(mode="json"),
    }, pair


def test_tool_with_a_random_checkpoint_caches_tokens_per_pair(
    sample_dir: Path, tmp_path: Path
) -> None:
    config = PVNConfig(dim=32, heads=2, blocks=2, registers=2, grid=(6, 8))
    path = tmp_path / "pvn.pt"
    save_pvn(path, PoseVerificationNetwork(config), {"version": "random"})
    tool = PVNVerifierTool(checkpoint=path)
    assert isinstance(tool.backbone, XFeatBackbone)
    ctx = ToolContext()
    first = tool.run(tool.parse_input(_sample_candidate(sample_dir, 0.0)[0]), ctx)
    second = tool.run(tool.parse_input(_sample_candidate(sample_dir, 5.0)[0]), ctx)
    assert first.status == second.status == "ok" and first.verifier == "pvn/random"
    assert first.pair_time_s > 0 and second.pair_time_s == 0.0
    assert second.time_s < first.time_s


@pytest.mark.skipif(not packaged_model_path("pvn.pt").is_file(), reason="no shipped PVN")
def test_shipped_pvn_loads_and_predicts_on_the_sample(sample_dir: Path) -> None:
    tool = PVNVerifierTool()
    out = tool.run(tool.parse_input(_sample_candidate(sample_dir, 0.0)[0]), ToolContext())
    assert out.status == "ok" and 0 <= out.e_R_hat <= 180 and 0 <= out.e_t_hat <= 90


def _tiny_data(pairs: int = 4) -> PVNData:
    rng = np.random.default_rng(0)
    config = PVNTrainConfig.preset("tiny").model
    n = config.grid[0] * config.grid[1]
    K = np.eye(3)
    K[0, 0] = K[1, 1] = 0.8
    R = [perturb_rotation(np.eye(3), 5.0, rng) for _ in range(pairs)]
    return PVNData(
        keys=[f"set/p{i}" for i in range(pairs)],
        tokens=rng.normal(size=(pairs, 2, n, config.token_dim)).astype(np.float16),
        K_norm=np.stack([np.stack([K, K])] * pairs),
        R_gt=np.stack(R),
        t_gt=np.tile([1.0, 0.0, 0.1], (pairs, 1)),
        groups=["set/a", "set/a", "set/b", "set/b"][:pairs],
        table=[[] for _ in range(pairs)],
    )


def test_training_resumes_from_its_last_checkpoint(tmp_path: Path) -> None:
    data = _tiny_data()
    config = PVNTrainConfig.preset("tiny")
    train, val = split_groups(data.groups, 0.5, seed=0)
    assert len(train) == 2 and len(val) == 2  # one whole scene held out
    first = train_pvn(data, train, val, config, run_dir=tmp_path, progress=False, max_seconds=0.0)
    assert first.steps_done == 1 and (tmp_path / "last.pt").is_file()
    # Without --resume the run folder is not trained over (its checkpoint would be lost).
    with pytest.raises(RunDirError, match="already holds a PVN run"):
        train_pvn(data, train, val, config, run_dir=tmp_path, progress=False)
    resumed = train_pvn(data, train, val, config, run_dir=tmp_path, resume=True, progress=False)
    assert resumed.steps_done == config.steps
    assert [c["step"] for c in resumed.curve if "val_loss" in c] == [config.steps]
    assert (tmp_path / "curve.json").is_file()
