import numpy as np
import pytest

from policies.fallback import FallbackConfig
from poseagent.evaluation.policy_eval import (
    MemoStepPredictor,
    PolicyInputs,
    PolicyRuns,
    choose_policy,
    fixed_choice,
    nested_policy_selection,
    oracle_at,
    policy_grid,
    predictions_matrix,
    run_policy,
    verifier_only,
)
from tools.core.metrics import pose_auc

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
    assert outcome.chosen is not None and outcome.chosen.tolist() == [0, 1]  # a, then b
    assert outcome.take(np.array([1])).chosen.tolist() == [1]  # type: ignore[union-attr]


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


def _planted_inputs(pairs: int = 40) -> tuple[PolicyInputs, np.ndarray]:
    """Rank-1 ('a') is right on even pairs and 30° off on odd ones, where 'b' is right; the
    verifier predicts every error exactly, so only a tight threshold falls back when needed."""
    errors = np.tile([0.5, 1.0, 90.0], (pairs, 1))
    errors[1::2, 0] = 30.0
    errors[1::2, 1] = 0.3
    inputs = PolicyInputs(
        estimators=["a", "b", "c"],
        errors=errors,
        ok=np.ones_like(errors, bool),
        pred_R=errors.copy(),
        pred_t=errors.copy(),
        seconds=np.ones_like(errors),
    )
    return inputs, np.tile([0, 1, 2], (pairs, 1))


def test_choose_policy_picks_the_best_point_within_the_compute_target() -> None:
    inputs, routes = _planted_inputs()
    grid = policy_grid(budgets=(1, 2, 3), tau_R=(0.25, 1.0, 50.0), tau_t=(1.0, 50.0))
    config, auc5, executed = choose_policy(inputs, routes, grid, max_mean_executed=2.0)
    assert executed <= 2.0
    for other in grid:
        outcome = run_policy(inputs, routes, other)
        if outcome.executed.mean() <= 2.0:
            assert pose_auc(outcome.errors, (5.0,))[0] <= auc5 + 1e-12
    # accepting rank-1 blindly (K=1 or a loose threshold) keeps the 30° errors
    assert config.K >= 2 and config.tau_R <= 1.0
    assert auc5 > pose_auc(inputs.errors[:, 0], (5.0,))[0]


def test_choose_policy_falls_back_to_the_cheapest_point_when_none_is_within_target() -> None:
    inputs, routes = _planted_inputs()
    grid = policy_grid(budgets=(2, 3), tau_R=(0.1,), tau_t=(0.1,))  # always runs on
    config, _, executed = choose_policy(inputs, routes, grid, max_mean_executed=1.0)
    assert config.K == 2 and executed == 2.0


def test_nested_selection_scores_each_fold_with_the_other_folds_choice() -> None:
    inputs, routes = _planted_inputs()
    folds = np.arange(40) % 4
    grid = policy_grid(budgets=(1, 2), tau_R=(0.25, 50.0), tau_t=(50.0,))
    nested, chosen = nested_policy_selection(inputs, routes, folds, grid)
    assert sorted(chosen) == [0, 1, 2, 3]
    for fold, config in chosen.items():
        held_out = folds == fold
        expected = run_policy(inputs.take(held_out), routes[held_out], config)
        np.testing.assert_array_equal(nested.errors[held_out], expected.errors)
        # Slicing the shared all-pairs runs chooses what running the other folds alone would.
        assert config == choose_policy(inputs.take(~held_out), routes[~held_out], grid)[0]
    # Shared runs give the same answer and must belong to these inputs and routes.
    runs = PolicyRuns(inputs, routes)
    again, _ = nested_policy_selection(inputs, routes, folds, grid, runs=runs)
    np.testing.assert_array_equal(again.errors, nested.errors)
    with pytest.raises(ValueError, match="other inputs or routes"):
        choose_policy(inputs, routes.copy(), grid, runs=runs)


def test_the_loop_uses_step_predictions_when_a_predictor_is_given() -> None:
    """A peer-reading verifier judges step k with only steps < k run: the replay must ask
    for those predictions, not reuse the all-candidates-known ones (which Verifier-only
    keeps using)."""
    calls: list[tuple[list[int], list[list[int]]]] = []

    def predictor(rows: np.ndarray, routes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        calls.append((rows.tolist(), routes.tolist()))
        # Alone, every rank-1 looks bad; later steps look good.
        step_R = np.where(np.arange(routes.shape[1]) == 0, 9.0, 0.1)
        return np.tile(step_R, (len(rows), 1)), np.tile(step_R, (len(rows), 1))

    memo = MemoStepPredictor(predictor)
    inputs = PolicyInputs(
        INPUTS.estimators,
        INPUTS.errors,
        INPUTS.ok,
        INPUTS.pred_R,
        INPUTS.pred_t,
        INPUTS.seconds,
        memo,
    )
    config = FallbackConfig(tau_R=0.5, tau_t=6.0, K=2)
    outcome = run_policy(inputs, ROUTES, config)
    # Static predictions accept pair 0's rank-1; step predictions reject it and take b.
    assert run_policy(INPUTS, ROUTES, config).errors.tolist() == [1.0, 2.0]
    assert outcome.errors.tolist() == [8.0, 2.0]
    assert outcome.executed.tolist() == [2, 2]
    assert verifier_only(inputs).errors.tolist() == verifier_only(INPUTS).errors.tolist()
    # A subset keeps the predictor's pair numbering; the memo answers repeats.
    second = inputs.take(np.array([1]))
    assert second.rows is not None and second.rows.tolist() == [1]
    run_policy(second, ROUTES[1:], config)
    run_policy(inputs, ROUTES, FallbackConfig(tau_R=1.0, tau_t=6.0, K=2))
    assert calls == [([0, 1], ROUTES.tolist())]
