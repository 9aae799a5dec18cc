"""``verify_pvn``: the Pose Verification Network as a typed tool.

Per pair, the frozen backbone's tokens are computed once from the profile-resolution views
(shared with the profiling agent through ``profile/images``) and kept in ``ctx.cache``; per
candidate only the PVN blocks run. The checkpoint ships at ``poseagent/models/pvn.pt``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from agentkit.tool import ToolContext
from tools.profilers.base import ProfileInput, pair_images
from tools.verifiers.base import VerifierTool, VerifyInput
from tools.verifiers.geometric import TRANSLATION_MAX_DEG, packaged_model_path
from tools.verifiers.pvn.backbone import Backbone, PairTokens, create_backbone
from tools.verifiers.pvn.model import PoseVerificationNetwork, load_pvn

DEFAULT_CHECKPOINT = "pvn.pt"
TOKENS_CACHE_KEY = "verify/pvn_tokens"
"""``ctx.cache`` entry: (pair source, backbone name, :class:`PairTokens`)."""


def tokens_tensor(tokens: PairTokens, grid: tuple[int, int]) -> torch.Tensor:
    """(2, C, rows', cols') cached tokens → (1, 2, N, C) PVN input at the model's grid."""
    grid_tensor = torch.from_numpy(tokens.tokens).float()
    if tuple(grid_tensor.shape[-2:]) != tuple(grid):
        grid_tensor = torch.nn.functional.adaptive_avg_pool2d(grid_tensor, grid)
    return grid_tensor.flatten(2).transpose(1, 2)[None]


class PVNVerifierTool(VerifierTool):
    """``verify_pvn``: predicted (e_R, e_t) from the PVN.

    ``model``: a network (e.g. freshly trained), or None to load ``checkpoint`` (default: the
    packaged ``pvn.pt``) on first use; ``backbone``: defaults to the one the checkpoint names.
    """

    def __init__(
        self,
        model: PoseVerificationNetwork | None = None,
        *,
        checkpoint: str | Path | None = None,
        backbone: Backbone | None = None,
        name: str = "verify_pvn",
    ) -> None:
        super().__init__(
            name,
            "Predict the rotation error and translation-direction error (degrees) of a "
            "candidate cam1_from_cam0 without ground truth with the Pose Verification Network: "
            "frozen backbone tokens of both images, transformer blocks conditioned on the "
            "candidate pose and intrinsics through projective positional encoding (PRoPE).",
        )
        self._model = model
        self._meta: dict[str, object] = {}
        self.checkpoint = checkpoint
        self._backbone = backbone

    @property
    def model(self) -> PoseVerificationNetwork:
        if self._model is None:
            path = (
                packaged_model_path(DEFAULT_CHECKPOINT)
                if self.checkpoint is None
                else Path(self.checkpoint)
            )
            self._model, self._meta = load_pvn(path)
        return self._model

    @property
    def backbone(self) -> Backbone:
        if self._backbone is None:
            self._backbone = create_backbone(
                self.model.config.backbone, grid=self.model.config.grid
            )
        return self._backbone

    @property
    def verifier_id(self) -> str:
        _ = self.model
        return f"pvn/{self._meta.get('version', 'unversioned')}"

    def setup(self) -> None:
        """Load the checkpoint and the backbone network (idempotent), outside any timing."""
        self.backbone.setup()

    def pair_tokens(self, args: VerifyInput, ctx: ToolContext) -> tuple[PairTokens, float]:
        """The pair's backbone tokens (cached in ``ctx.cache``) and the seconds spent now."""
        source = (args.image0, args.image1, json.dumps([args.K0, args.K1]))
        cached = ctx.cache.get(TOKENS_CACHE_KEY)
        if cached is not None and cached[0] == source and cached[1] == self.backbone.name:
            return cached[2], 0.0
        start = time.perf_counter()
        images = pair_images(
            ProfileInput(image0=args.image0, image1=args.image1, K0=args.K0, K1=args.K1), ctx
        )
        view0, view1 = images.views
        tokens = self.backbone.pair_tokens(view0.rgb, view0.K, view1.rgb, view1.K)
        ctx.cache[TOKENS_CACHE_KEY] = (source, self.backbone.name, tokens)
        return tokens, time.perf_counter() - start

    @torch.inference_mode()
    def predict(self, args: VerifyInput, ctx: ToolContext) -> tuple[float, float, float]:
        model = self.model.eval()
        tokens, pair_time = self.pair_tokens(args, ctx)
        pose = args.candidate.cam1_from_cam0
        assert pose is not None  # run() only calls predict for ok candidates
        out = (
            model(
                tokens_tensor(tokens, model.config.grid),
                torch.from_numpy(tokens.K_norm).float()[None],
                torch.from_numpy(pose.matrix()).float()[None],
            )[0]
            .numpy()
            .astype(np.float64)
        )
        return float(min(out[0], 180.0)), float(min(out[1], TRANSLATION_MAX_DEG)), pair_time
