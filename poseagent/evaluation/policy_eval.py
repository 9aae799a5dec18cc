"""Strategy errors over cached tables: routes, verifier predictions and the fallback policy.

Every strategy is evaluated on the same pairs from the same numbers: the candidate table's true
errors and runtimes, out-of-fold ranker scores (a model that never saw the pair's scene) and
out-of-fold verifier predictions. The fallback policy is the very function the agent's planner
calls (:func:`policies.fallback.decide`), replayed over the recorded per-candidate predictions, so
a sweep over K and thresholds costs no estimator run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from policies.fallback import FallbackConfig, VerifiedCandidate, decide


@dataclass(frozen=True)
class PolicyInputs:
    """(P, N) arrays over pairs × estimators (estimator order fixed by ``estimators``).

    ``errors``: true max(e_R, e_t), 180 for failures; ``ok``: the estimator returned a pose;
    ``pred_R``/``pred_t``: verifier predictions (degrees); ``seconds``: estimator wall time.
    """

    estimators: list[str]
    errors: np.ndarray
    ok: np.ndarray
    pred_R: np.ndarray
    pred_t: np.ndarray
    seconds: np.ndarray


@dataclass(frozen=True)
class StrategyOutcome:
    """Per pair: the error of the returned pose, how many estimators ran and their seconds."""

    errors: np.ndarray
    executed: np.ndarray
    seconds: np.ndarray


def run_policy(inputs: PolicyInputs, routes: np.ndarray, config: FallbackConfig) -> StrategyOutcome:
    """The agent's loop per pair: run the route in order until the policy stops."""
    n_pairs, n_est = inputs.errors.shape
    errors = np.empty(n_pairs)
    executed = np.empty(n_pairs, dtype=np.int64)
    seconds = np.empty(n_pairs)
    for p in range(n_pairs):
        verified: list[VerifiedCandidate] = []
        for step, e in enumerate(routes[p], start=1):
            verified.append(
                VerifiedCandidate(
                    estimator=inputs.estimators[e],
                    ok=bool(inputs.ok[p, e]),
                    e_R_hat=float(inputs.pred_R[p, e]),
                    e_t_hat=float(inputs.pred_t[p, e]),
                )
            )
            decision = decide(verified, config, remaining=n_est - step)
            if decision.kind != "continue":
                break
        assert decision.chosen is not None
        ran = routes[p, : len(verified)]
        errors[p] = inputs.errors[p, routes[p, decision.chosen]]
        executed[p] = len(verified)
        seconds[p] = inputs.seconds[p, ran].sum()
    return StrategyOutcome(errors, executed, seconds)


def verifier_only(inputs: PolicyInputs) -> StrategyOutcome:
    """Run every estimator, return the candidate with the smallest predicted max error."""
    predicted = np.where(inputs.ok, np.maximum(inputs.pred_R, inputs.pred_t), np.inf)
    choice = np.argmin(predicted, axis=1)
    n_pairs, n_est = inputs.errors.shape
    return StrategyOutcome(
        inputs.errors[np.arange(n_pairs), choice],
        np.full(n_pairs, n_est),
        inputs.seconds.sum(axis=1),
    )


def fixed_choice(inputs: PolicyInputs, routes: np.ndarray, k: int) -> StrategyOutcome:
    """The route's k-th estimator alone (Rank-k), no verifier."""
    n_pairs = inputs.errors.shape[0]
    chosen = routes[:, k - 1]
    return StrategyOutcome(
        inputs.errors[np.arange(n_pairs), chosen],
        np.ones(n_pairs, dtype=np.int64),
        inputs.seconds[np.arange(n_pairs), chosen],
    )


def oracle_at(inputs: PolicyInputs, routes: np.ndarray, k: int) -> StrategyOutcome:
    """Best true error among the route's first k estimators (needs ground truth)."""
    top = routes[:, :k]
    rows = np.arange(inputs.errors.shape[0])[:, None]
    return StrategyOutcome(
        inputs.errors[rows, top].min(axis=1),
        np.full(inputs.errors.shape[0], k),
        inputs.seconds[rows, top].sum(axis=1),
    )


def predictions_matrix(
    pair_keys: Sequence[str],
    estimators: Sequence[str],
    predictions: Mapping[tuple[str, str], tuple[float, float]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, N) predicted e_R, e_t and a mask of where a prediction exists."""
    shape = (len(pair_keys), len(estimators))
    pred_R, pred_t, have = np.full(shape, np.inf), np.full(shape, np.inf), np.zeros(shape, bool)
    for p, pair in enumerate(pair_keys):
        for e, name in enumerate(estimators):
            value = predictions.get((pair, name))
            if value is not None:
                pred_R[p, e], pred_t[p, e] = value
                have[p, e] = True
    return pred_R, pred_t, have
