"""Training the PVN on cached backbone tokens: table candidates + unlimited augmentation.

The backbone is frozen, so each pair's tokens are read once from the verifier cache
(:mod:`poseagent.verification.pair_cache`) and held in memory; a training step only runs the
PVN blocks. Each batch item picks a training pair, then a candidate: a table candidate (with
probability ``table_fraction`` when the pair has any; perturbed half of the time) or a
synthetic one sampled around the ground truth with log-uniform errors over the whole range.

Loss ``|log(1+ê_R) − log(1+e_R)| + λ_t |log(1+ê_t) − log(1+e_t)|``, AdamW (lr 3e-4, weight
decay 0.1), linear warm-up then cosine decay. Validation is scene-disjoint: whole
``dataset/scene`` groups are held out, scored on a fixed set of their candidates every
``val_every`` steps (the validation curve, ``curve.json`` / ``curve.png`` in the run folder).
Training resumes from ``<run_dir>/last.pt`` (``--resume``) with optimiser, schedule and RNG
state, so an interrupted run continues exactly where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from tqdm import tqdm

from poseagent.verification.augment import (
    pair_rng,
    perturbed_candidates,
    synthetic_candidates,
)
from poseagent.verification.dataset import VerifierData, load_verifier_data
from poseagent.verification.pair_cache import PairCache
from tools.core.dataset import Dataset
from tools.verifiers.pvn.model import PoseVerificationNetwork, PVNConfig, pvn_loss, save_pvn


class RunDirError(ValueError):
    """The run folder cannot be used as asked: it holds another run, or one of another config."""


class PVNTrainConfig(BaseModel):
    """Optimisation and sampling settings of a PVN run."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    model: PVNConfig = PVNConfig()
    steps: int = Field(3000, ge=1)
    batch_size: int = Field(32, ge=1)
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = Field(0.1, ge=0)
    warmup_steps: int = Field(100, ge=0)
    lambda_t: float = Field(1.0, ge=0)
    # Share of a batch drawn from table candidates (for pairs that have some); the rest is
    # synthetic around the ground truth.
    table_fraction: float = Field(0.5, ge=0, le=1)
    # Share of the table candidates drawn that are perturbed first.
    perturb_fraction: float = Field(0.5, ge=0, le=1)
    # Scene-disjoint validation: this share of dataset/scene groups is held out (0: none).
    val_group_fraction: float = Field(0.15, ge=0, lt=1)
    val_synthetic_per_pair: int = Field(4, ge=0)
    val_every: int = Field(100, ge=1)
    checkpoint_every: int = Field(100, ge=1)
    seed: int = 0

    @classmethod
    def preset(cls, name: str) -> PVNTrainConfig:
        """Named configurations (the CLI's ``--preset``):

        - ``hour``: the documented full run that produced ``poseagent/models/pvn.pt``, at the
          default 12×16 token grid: 3000 steps of 32 candidates, about 1.2 s a step with ONE
          thread on the shared 2-core machine (2 threads were slower), 59 minutes for the shipped
          checkpoint; resumable with ``--resume``;
        - ``quick``: the same blocks on the cached tokens pooled to 6×8 (0.23 s a step, 4.5×
          cheaper), 600 steps in about 3 minutes (the checkpoint shipped before the hour run);
        - ``fold``: the per-fold run of ``poseagent verify eval --verifiers pvn``;
        - ``tiny``: a seconds-long smoke run for tests.
        """
        presets: dict[str, dict[str, Any]] = {
            "hour": {},
            "quick": {
                "steps": 600,
                "val_every": 50,
                "checkpoint_every": 50,
                "warmup_steps": 30,
                "model": PVNConfig(grid=(6, 8)),
            },
            "fold": {
                "steps": 200,
                "val_group_fraction": 0.0,
                "warmup_steps": 20,
                "val_every": 1000,
                "checkpoint_every": 1000,
                "model": PVNConfig(grid=(6, 8)),
            },
            "tiny": {
                "steps": 5,
                "batch_size": 4,
                "warmup_steps": 1,
                "val_every": 5,
                "checkpoint_every": 5,
                "model": PVNConfig(dim=32, heads=2, blocks=2, registers=2, grid=(3, 4)),
            },
        }
        if name not in presets:
            raise ValueError(f"unknown PVN preset '{name}' (known: {', '.join(presets)})")
        return cls(**presets[name])


@dataclass
class PVNData:
    """Everything a run samples from, in memory.

    ``keys``: (P,) pair keys; ``tokens``: (P, 2, N, C) float16 backbone tokens; ``K_norm``:
    (P, 2, 3, 3); ``R_gt``/``t_gt``: (P, 3, 3) / (P, 3) true ``cam1_from_cam0``; ``groups``:
    (P,) ``dataset/scene``; ``table``: per pair, (R, t, e_R, e_t) of its working table
    candidates.
    """

    keys: list[str]
    tokens: np.ndarray
    K_norm: np.ndarray
    R_gt: np.ndarray
    t_gt: np.ndarray
    groups: list[str]
    table: list[list[tuple[np.ndarray, np.ndarray, float, float]]]

    def index(self) -> dict[str, int]:
        return {key: i for i, key in enumerate(self.keys)}


def load_pvn_data(
    data: VerifierData, pair_cache: PairCache, config: PVNConfig, keys: Sequence[str] | None = None
) -> tuple[PVNData, list[str]]:
    """Tokens of every pair with cached tokens of ``config.backbone``; missing pairs listed."""
    rows, cols = config.grid
    out_keys, tokens, K_norm, R_gt, t_gt, groups, table = [], [], [], [], [], [], []
    missing = []
    for key in sorted(data.pairs if keys is None else keys):
        record = data.pairs[key]
        cached = pair_cache.load_tokens(record.dataset, record.pair.pair_id, config.backbone)
        if cached is None:
            missing.append(key)
            continue
        grid = torch.from_numpy(cached.tokens)
        if tuple(grid.shape[-2:]) != (rows, cols):
            # A coarser PVN grid than the cached one: pool the cached tokens down.
            grid = torch.nn.functional.adaptive_avg_pool2d(grid, (rows, cols))
        out_keys.append(key)
        tokens.append(grid.flatten(2).transpose(1, 2).numpy().astype(np.float16))
        K_norm.append(cached.K_norm)
        R_gt.append(record.R_gt)
        t_gt.append(record.t_gt)
        groups.append(record.group)
        table.append(
            [
                (c.R, c.t, c.e_R, c.e_t)
                for c in data.table.get(key, [])
                if c.ok and c.R is not None and c.t is not None
            ]
        )
    if not out_keys:
        return PVNData(
            [],
            np.zeros((0, 2, rows * cols, config.token_dim), np.float16),
            np.zeros((0, 2, 3, 3)),
            np.zeros((0, 3, 3)),
            np.zeros((0, 3)),
            [],
            [],
        ), missing
    return PVNData(
        out_keys, np.stack(tokens), np.stack(K_norm), np.stack(R_gt), np.stack(t_gt), groups, table
    ), missing


def pose_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t).reshape(3)
    return T


@dataclass
class Batch:
    """Tensors of one batch: tokens (B, 2, N, C), K_norm (B, 2, 3, 3), poses (B, 4, 4),
    e_R / e_t (B,) degrees."""

    tokens: torch.Tensor
    K_norm: torch.Tensor
    poses: torch.Tensor
    e_R: torch.Tensor
    e_t: torch.Tensor


def make_batch(
    data: PVNData, items: Sequence[tuple[int, np.ndarray, np.ndarray, float, float]]
) -> Batch:
    """Stack (pair index, R, t, e_R, e_t) items into tensors."""
    index = [i for i, *_ in items]
    return Batch(
        torch.from_numpy(data.tokens[index].astype(np.float32)),
        torch.from_numpy(data.K_norm[index]).float(),
        torch.from_numpy(np.stack([pose_matrix(R, t) for _, R, t, _, _ in items])).float(),
        torch.tensor([e for *_, e, _ in items], dtype=torch.float32),
        torch.tensor([e for *_, e in items], dtype=torch.float32),
    )


def sample_items(
    data: PVNData, pairs: np.ndarray, count: int, rng: np.random.Generator, config: PVNTrainConfig
) -> list[tuple[int, np.ndarray, np.ndarray, float, float]]:
    """``count`` random training candidates from the pair indices ``pairs``."""
    items = []
    for i in rng.choice(pairs, size=count):
        R_gt, t_gt = data.R_gt[i], data.t_gt[i]
        table = data.table[i]
        if table and rng.random() < config.table_fraction:
            R, t, e_R, e_t = table[int(rng.integers(len(table)))]
            if rng.random() < config.perturb_fraction:
                c = perturbed_candidates(R, t, R_gt, t_gt, 1, rng)[0]
                R, t, e_R, e_t = c.R, c.t, c.e_R, c.e_t
        else:
            c = synthetic_candidates(R_gt, t_gt, 1, rng)[0]
            R, t, e_R, e_t = c.R, c.t, c.e_R, c.e_t
        items.append((int(i), R, t, float(e_R), float(e_t)))
    return items


def validation_items(
    data: PVNData, pairs: np.ndarray, config: PVNTrainConfig, seed: int
) -> list[tuple[int, np.ndarray, np.ndarray, float, float]]:
    """A fixed validation set: every table candidate of the pairs plus seeded synthetic ones."""
    items = []
    for i in pairs:
        for R, t, e_R, e_t in data.table[i]:
            items.append((int(i), R, t, e_R, e_t))
        rng = pair_rng(data.keys[i], seed + 7919)
        for c in synthetic_candidates(
            data.R_gt[i], data.t_gt[i], config.val_synthetic_per_pair, rng
        ):
            items.append((int(i), c.R, c.t, c.e_R, c.e_t))
    return items


def split_groups(
    groups: Sequence[str], fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) pair indices with whole groups held out (at least one when fraction > 0)."""
    names = sorted(set(groups))
    if fraction <= 0 or len(names) < 2:
        return np.arange(len(groups)), np.zeros(0, dtype=int)
    order = np.random.default_rng(seed).permutation(len(names))
    count = max(1, round(fraction * len(names)))
    held = {names[j] for j in order[:count]}
    val = np.array([i for i, g in enumerate(groups) if g in held], dtype=int)
    train = np.array([i for i, g in enumerate(groups) if g not in held], dtype=int)
    return train, val


@torch.inference_mode()
def predict_items(
    model: PoseVerificationNetwork,
    data: PVNData,
    items: Sequence[tuple[int, np.ndarray, np.ndarray, float, float]],
    batch_size: int = 64,
) -> np.ndarray:
    """(len(items), 2) predicted (ê_R, ê_t) in degrees."""
    model.eval()
    out = []
    for start in range(0, len(items), batch_size):
        batch = make_batch(data, items[start : start + batch_size])
        out.append(model(batch.tokens, batch.K_norm, batch.poses).numpy())
    return np.concatenate(out) if out else np.zeros((0, 2))


def evaluate_items(
    model: PoseVerificationNetwork,
    data: PVNData,
    items: Sequence[tuple[int, np.ndarray, np.ndarray, float, float]],
    lambda_t: float,
) -> dict[str, float]:
    """Loss and MAE (degrees) of the predictions on ``items``."""
    predicted = predict_items(model, data, items)
    e_R = np.array([it[3] for it in items])
    e_t = np.array([it[4] for it in items])
    loss = np.abs(np.log1p(predicted[:, 0]) - np.log1p(e_R)) + lambda_t * np.abs(
        np.log1p(predicted[:, 1]) - np.log1p(e_t)
    )
    return {
        "val_loss": float(loss.mean()),
        "val_mae_R": float(np.abs(predicted[:, 0] - e_R).mean()),
        "val_mae_t": float(np.abs(predicted[:, 1] - e_t).mean()),
    }


def cosine_schedule(step: int, config: PVNTrainConfig) -> float:
    """Learning-rate factor: linear warm-up, then cosine decay to 0 at ``config.steps``."""
    if step < config.warmup_steps:
        return (step + 1) / config.warmup_steps
    progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def plot_curve(curve: Sequence[dict[str, float]], path: Path) -> None:
    """Training and validation loss against steps (PNG, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    steps = [c["step"] for c in curve]
    axis.plot(steps, [c["train_loss"] for c in curve], label="train (running mean)")
    val = [(c["step"], c["val_loss"]) for c in curve if "val_loss" in c]
    if val:
        axis.plot(*zip(*val, strict=True), marker="o", label="validation (held-out scenes)")
    axis.set_xlabel("step")
    axis.set_ylabel("|Δ log(1+e_R)| + λ_t |Δ log(1+e_t)|")
    axis.set_title("PVN training")
    axis.legend()
    axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


@dataclass
class TrainResult:
    model: PoseVerificationNetwork
    curve: list[dict[str, float]]
    steps_done: int
    seconds: float


def train_pvn(
    data: PVNData,
    train_pairs: np.ndarray,
    val_pairs: np.ndarray,
    config: PVNTrainConfig,
    *,
    run_dir: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    max_seconds: float | None = None,
) -> TrainResult:
    """Train (or resume) a PVN; checkpoints and the curve go to ``run_dir`` when given.

    ``max_seconds`` stops early (after a checkpoint), leaving a run that ``resume`` continues.
    """
    torch.manual_seed(config.seed)
    model = PoseVerificationNetwork(config.model)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: cosine_schedule(s, config))
    rng = np.random.default_rng(config.seed)
    step, curve, elapsed = 0, [], 0.0
    last = run_dir / "last.pt" if run_dir is not None else None
    if last is not None and last.is_file():
        if not resume:
            # Starting again would overwrite that run's checkpoint (up to an hour of training).
            raise RunDirError(
                f"{run_dir} already holds a PVN run ({last.name}): pass --resume to continue "
                "it, or use another --run-dir"
            )
        state = torch.load(str(last), map_location="cpu", weights_only=True)
        if state["config"] != config.model_dump_json():
            raise RunDirError(f"{last} was written with another config; use a new --run-dir")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        step, curve, elapsed = int(state["step"]), json.loads(state["curve"]), state["seconds"]
        rng.bit_generator.state = json.loads(state["numpy_rng"])
        torch.set_rng_state(state["torch_rng"])
    val_items = validation_items(data, val_pairs, config, config.seed) if len(val_pairs) else []

    def checkpoint() -> None:
        if last is None:
            return
        assert run_dir is not None
        run_dir.mkdir(parents=True, exist_ok=True)
        temporary = last.with_suffix(".tmp")
        torch.save(
            {
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "step": step,
                "curve": json.dumps(curve),
                "seconds": elapsed,
                "numpy_rng": json.dumps(rng.bit_generator.state),
                "torch_rng": torch.get_rng_state(),
                "config": config.model_dump_json(),
            },
            temporary,
        )
        temporary.replace(last)
        (run_dir / "curve.json").write_text(json.dumps(curve, indent=1))
        if curve:
            plot_curve(curve, run_dir / "curve.png")

    start = time.perf_counter() - elapsed
    running: float | None = None
    bar = tqdm(total=config.steps, initial=step, desc="pvn", disable=not progress, unit="step")
    while step < config.steps:
        model.train()
        batch = make_batch(data, sample_items(data, train_pairs, config.batch_size, rng, config))
        loss = pvn_loss(
            model(batch.tokens, batch.K_norm, batch.poses), batch.e_R, batch.e_t, config.lambda_t
        )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        scheduler.step()
        step += 1
        value = loss.item()
        running = value if running is None else 0.95 * running + 0.05 * value
        bar.update(1)
        bar.set_postfix(loss=f"{running:.3f}")
        record: dict[str, float] = {
            "step": step,
            "train_loss": running,
            "lr": float(scheduler.get_last_lr()[0]),
        }
        if val_items and (step % config.val_every == 0 or step == config.steps):
            record.update(evaluate_items(model, data, val_items, config.lambda_t))
            bar.write(
                f"step {step}: val loss {record['val_loss']:.3f}, MAE R "
                f"{record['val_mae_R']:.2f}°, t {record['val_mae_t']:.2f}°"
            )
        if step % 10 == 0 or "val_loss" in record or step == config.steps:
            curve.append(record)
        elapsed = time.perf_counter() - start
        out_of_time = max_seconds is not None and elapsed >= max_seconds
        if step % config.checkpoint_every == 0 or step == config.steps or out_of_time:
            checkpoint()
        if out_of_time:
            break
    bar.close()
    model.eval()
    return TrainResult(model, curve, step, time.perf_counter() - start)


def train_pvn_command(
    datasets: Sequence[Dataset],
    tables: Path,
    cache_root: Path,
    out: Path,
    config: PVNTrainConfig,
    *,
    run_dir: Path,
    resume: bool = False,
    progress: bool = True,
    max_seconds: float | None = None,
) -> dict[str, Any]:
    """``poseagent verify train --verifier pvn``: train on every cached pair, write ``out``."""
    data = load_verifier_data(datasets, tables)
    pvn_data, missing = load_pvn_data(data, PairCache(cache_root), config.model)
    if not pvn_data.keys:
        raise ValueError("no cached backbone tokens: run 'poseagent verify cache' first")
    train, val = split_groups(pvn_data.groups, config.val_group_fraction, config.seed)
    result = train_pvn(
        pvn_data,
        train,
        val,
        config,
        run_dir=run_dir,
        resume=resume,
        progress=progress,
        max_seconds=max_seconds,
    )
    final = next((c for c in reversed(result.curve) if "val_loss" in c), {})
    digest = hashlib.sha256()
    for value in result.model.state_dict().values():
        digest.update(value.detach().numpy().tobytes())
    meta = {
        "version": digest.hexdigest()[:12],
        "steps": result.steps_done,
        "planned_steps": config.steps,
        "train_seconds": round(result.seconds, 1),
        "train_pairs": len(train),
        "val_pairs": len(val),
        "val_groups": sorted({pvn_data.groups[i] for i in val}),
        "final_validation": final,
        "train_config": config.model_dump_json(),
    }
    save_pvn(out, result.model, meta)
    return {
        "checkpoint": str(out),
        "pairs_without_tokens": len(missing),
        **{k: v for k, v in meta.items() if k != "train_config"},
    }
