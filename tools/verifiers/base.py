"""The verifier-tool contract: a candidate pose in, predicted errors out.

A verifier predicts, without ground truth, the rotation error ``e_R`` and the
translation-direction error ``e_t`` (degrees, DESIGN.md's definitions) of a candidate
``cam1_from_cam0``. Tools are named ``verify_<name>``; the PoseAgent planner calls them with the
pair's input plus ``candidate`` (a :class:`~tools.core.candidate.PoseCandidate` as JSON) and
reads ``e_R_hat`` / ``e_t_hat``; the fallback policy decides on those.

Expected failures are values: a candidate without a pose scores the failure error (180°), and a
pair whose images cannot be read gives ``status="failed"`` with 180° too, so the policy never
accepts such a candidate and the loop goes on.
"""

from __future__ import annotations

import time
from abc import abstractmethod
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from agentkit.tool import Tool, ToolContext
from tools.core.candidate import PoseCandidate
from tools.core.images import ImageLoadError
from tools.core.metrics import FAILURE_ERROR_DEG
from tools.core.pose import Intrinsics, Matrix3

VerifyStatus = Literal["ok", "no_pose", "failed"]
"""``ok``: predicted; ``no_pose``: the candidate has no pose (its estimator failed), scored as
a failure; ``failed``: the verifier could not look at the pair (unreadable images)."""


class VerifyInput(BaseModel):
    """Arguments of a ``verify_*`` tool: the pair as the estimators got it, and one candidate."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    image0: str = Field(description="path of image 0")
    image1: str = Field(description="path of image 1")
    K0: Matrix3 = Field(description="3x3 intrinsics of image 0, pixels of the file as given")
    K1: Matrix3 = Field(description="3x3 intrinsics of image 1, pixels of the file as given")
    candidate: PoseCandidate = Field(description="the estimator's candidate to verify")

    @field_validator("K0", "K1")
    @classmethod
    def _valid_intrinsics(cls, value: list[list[float]]) -> list[list[float]]:
        Intrinsics(K=value)
        return value


class VerifyOutput(BaseModel):
    """Predicted errors of one candidate.

    ``e_R_hat``/``e_t_hat``: predicted rotation / translation-direction error, degrees
    (translation folded to [0, 90] like the metric, rotation in [0, 180]); ``time_s``: wall time
    of this call, including pair-level work done on the pair's first candidate;
    ``pair_time_s``: the part of it spent on that pair-level work (profile matches, backbone
    features; 0 when they were already in the run context); ``verifier``: which model answered.
    """

    model_config = ConfigDict(frozen=True)

    e_R_hat: float = Field(ge=0)
    e_t_hat: float = Field(ge=0)
    time_s: float = Field(ge=0)
    pair_time_s: float = Field(0.0, ge=0)
    verifier: str
    status: VerifyStatus = "ok"
    message: str = ""


class VerifierTool(Tool[VerifyInput, VerifyOutput]):
    """Base of ``verify_*`` tools: subclasses implement :meth:`predict` for an ok candidate."""

    input_model: ClassVar[type[BaseModel]] = VerifyInput
    output_model: ClassVar[type[BaseModel]] = VerifyOutput

    @property
    @abstractmethod
    def verifier_id(self) -> str:
        """A short identity of the model answering (name and checkpoint version)."""

    def parse_input(self, raw: Any) -> VerifyInput:
        """:meth:`Tool.parse_input`, typed: the validated :class:`VerifyInput`."""
        parsed = super().parse_input(raw)
        assert isinstance(parsed, VerifyInput)
        return parsed

    @abstractmethod
    def predict(self, args: VerifyInput, ctx: ToolContext) -> tuple[float, float, float]:
        """(e_R_hat, e_t_hat, pair_time_s) for a candidate that has a pose."""

    def note_verified(self, args: VerifyInput, ctx: ToolContext) -> None:
        """Record, without predicting, that ``args.candidate`` was verified in this run by
        someone else (a trace's recorded answer, a stored prediction). A verifier whose
        prediction depends on earlier candidates of the pair overrides it; others keep no
        such state."""

    def run(self, args: VerifyInput, ctx: ToolContext) -> VerifyOutput:
        start = time.perf_counter()
        if not args.candidate.ok:
            return VerifyOutput(
                e_R_hat=FAILURE_ERROR_DEG,
                e_t_hat=FAILURE_ERROR_DEG,
                time_s=time.perf_counter() - start,
                verifier=self.verifier_id,
                status="no_pose",
                message=f"candidate status '{args.candidate.status}': no pose to verify",
            )
        try:
            e_R_hat, e_t_hat, pair_time_s = self.predict(args, ctx)
        except ImageLoadError as e:
            return VerifyOutput(
                e_R_hat=FAILURE_ERROR_DEG,
                e_t_hat=FAILURE_ERROR_DEG,
                time_s=time.perf_counter() - start,
                verifier=self.verifier_id,
                status="failed",
                message=str(e),
            )
        return VerifyOutput(
            e_R_hat=e_R_hat,
            e_t_hat=e_t_hat,
            time_s=time.perf_counter() - start,
            pair_time_s=pair_time_s,
            verifier=self.verifier_id,
        )
