import numpy as np

from policies.fallback import FallbackConfig
from poseagent.evaluation.policy_eval import (
    PolicyInputs,
    fixed_choice,
    oracle_at,
    predictions_matrix,
    run_policy,
    verifier_only,
)

# Two pairs × three estimators a, b, c.
INPUTS = PolicyInputs(
    estimators=["a", "b", "c"],
    errors=np.array([[1.0, 8.0, 3.0], [20.0, 2.0, 180.0]]),
    ok=np.array([[True, True, True], [True, True, False]]),
    pred_R=np.array([[0.2, 3.0, 0.8], [4.0, 0.3, 0.0]]),
    pred_t=np.array([[1.0, 9.0, 2.0], [30.0, 1.0, 0.0]]),
    seconds=np.array([[1.0, 2.0, 4.0], [1.0, 2.0, 4.0]]),
)
ROUTES = np.array([[0, 1, 2], [0, 1, 2]])


def test_policy_accepts_rank1_or_runs_on() -> None:
    outcome = run_policy(INPUTS, ROUTES, FallbackConfig(tau_R=0.5, tau_t=6.0, K=4))
    # pair 0: rank-1 passes -> its error; pair 1: b passes and improves on a -> b's error
    assert outcome.errors.tolist() == [1.0, 2.0]
    assert outcome.executed.tolist() == [1, 2]
    assert outcome.seconds.tolist() == [1.0, 3.0]


def test_budget_one_is_rank1() -> None:
    outcome = run_policy(INPUTS, ROUTES, FallbackConfig(K=1))
    assert outcome.errors.tolist() == fixed_choice(INPUTS, ROUTES, 1).errors.tolist()


def test_failed_candidate_is_never_chosen_by_verifier_only() -> None:
    # pair 1's c has (bogus) zero predictions but failed: b wins
    outcome = verifier_only(INPUTS)
    assert outcome.errors.tolist() == [1.0, 2.0]
    assert outcome.seconds.tolist() == [7.0, 7.0]


def test_oracle_at_k() -> None:
    assert oracle_at(INPUTS, ROUTES, 2).errors.tolist() == [1.0, 2.0]
    assert oracle_at(INPUTS, ROUTES[:, ::-1], 1).errors.tolist() == [3.0, 180.0]


def test_predictions_matrix_marks_missing() -> None:
    pred_R, _, have = predictions_matrix(["p"], ["a", "b"], {("p", "a"): (1.0, 2.0)})
    assert have.tolist() == [[True, False]]
    assert pred_R[0, 0] == 1.0 and np.isinf(pred_R[0, 1])
