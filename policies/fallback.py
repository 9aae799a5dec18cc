"""The fallback policy of DESIGN.md: accept a verified candidate, or run the next estimator.

With thresholds ``tau_R``, ``tau_t`` (degrees) and budget ``K``:

- step 1: accept the rank-1 candidate if ``ê_R < tau_R and ê_t < tau_t``;
- step k > 1: accept if it passes the thresholds AND improves on rank-1 in both predicted errors;
- otherwise run the next estimator until K have run; if none was accepted, return the candidate
  with the smallest predicted ``max(ê_R, ê_t)`` among those that improve on rank-1 in both, or
  rank-1 if none does.

A failed candidate is never accepted and its predicted errors count as infinite, so any working
candidate improves on a failed rank-1. The policy is a pure function of the verified candidates so
far: audit and replay recompute every decision from the recorded predictions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

DecisionKind = Literal["accept", "continue", "fallback"]


class FallbackConfig(BaseModel):
    """Thresholds and budget. The paper used K=4, 0.5°, 6°; these defaults are the point of
    ``poseagent eval``'s grid with the best AUC@5 at most 2 estimators a pair on average,
    chosen on the out-of-fold predictions of the committed tables (all 1,807 pairs, the
    verifier replayed step by step as in the agent; BENCHMARKS.md)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Maximum predicted rotation error (degrees) for a candidate to be accepted.
    tau_R: float = Field(5.0, gt=0)
    # Maximum predicted translation-direction error (degrees) for a candidate to be accepted.
    tau_t: float = Field(2.0, gt=0)
    # Most estimators run on one pair (the budget), rank-1 included.
    K: int = Field(4, ge=1)


class VerifiedCandidate(BaseModel):
    """An executed candidate as the policy sees it: who produced it, whether it has a pose, and
    the verifier's predicted errors (degrees)."""

    model_config = ConfigDict(frozen=True)

    estimator: str
    ok: bool
    e_R_hat: float | None = None
    e_t_hat: float | None = None

    @property
    def predicted(self) -> tuple[float, float]:
        if not self.ok or self.e_R_hat is None or self.e_t_hat is None:
            return math.inf, math.inf
        return float(self.e_R_hat), float(self.e_t_hat)

    @property
    def predicted_max(self) -> float:
        return max(self.predicted)


class PolicyDecision(BaseModel):
    """What the policy decided after the latest candidate, and why.

    ``chosen`` is the index (into the executed candidates) of the answer when the decision ends
    the loop (``accept`` or ``fallback``), and None for ``continue``.
    """

    model_config = ConfigDict(frozen=True)

    kind: DecisionKind
    step: int
    chosen: int | None
    reason: str


def _passes(candidate: VerifiedCandidate, config: FallbackConfig) -> bool:
    e_R, e_t = candidate.predicted
    return candidate.ok and e_R < config.tau_R and e_t < config.tau_t


def _improves_on(candidate: VerifiedCandidate, reference: VerifiedCandidate) -> bool:
    (e_R, e_t), (ref_R, ref_t) = candidate.predicted, reference.predicted
    return candidate.ok and e_R < ref_R and e_t < ref_t


def decide(
    candidates: Sequence[VerifiedCandidate], config: FallbackConfig, remaining: int
) -> PolicyDecision:
    """Decide after the latest of ``candidates`` (executed in route order).

    ``remaining`` is how many estimators of the route have not run yet; the loop also stops when
    the budget ``K`` is spent.
    """
    if not candidates:
        raise ValueError("the policy needs at least one executed candidate")
    step = len(candidates)
    latest, rank1 = candidates[-1], candidates[0]
    e_R, e_t = latest.predicted
    thresholds = f"tau_R={config.tau_R}, tau_t={config.tau_t}"
    if step == 1 and _passes(latest, config):
        return PolicyDecision(
            kind="accept",
            step=step,
            chosen=0,
            reason=f"rank-1 {latest.estimator} passes ({e_R:.3g}, {e_t:.3g}) < ({thresholds})",
        )
    if step > 1 and _passes(latest, config) and _improves_on(latest, rank1):
        return PolicyDecision(
            kind="accept",
            step=step,
            chosen=step - 1,
            reason=f"{latest.estimator} passes ({thresholds}) and improves on "
            f"rank-1 in both errors",
        )
    if step < config.K and remaining > 0:
        why = "failed" if not latest.ok else f"predicted ({e_R:.3g}, {e_t:.3g}) not accepted"
        return PolicyDecision(
            kind="continue",
            step=step,
            chosen=None,
            reason=f"{latest.estimator} {why}; running the next estimator",
        )
    improving = [i for i, c in enumerate(candidates[1:], start=1) if _improves_on(c, rank1)]
    spent = "budget K spent" if step >= config.K else "route exhausted"
    if improving:
        best = min(improving, key=lambda i: (candidates[i].predicted_max, i))
        return PolicyDecision(
            kind="fallback",
            step=step,
            chosen=best,
            reason=f"{spent}; {candidates[best].estimator} has the smallest "
            "predicted max error among candidates improving on rank-1",
        )
    return PolicyDecision(
        kind="fallback",
        step=step,
        chosen=0,
        reason=f"{spent}; no candidate improves on rank-1 in both errors, returning rank-1",
    )
