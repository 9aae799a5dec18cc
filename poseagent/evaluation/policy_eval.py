"""Strategy errors over cached tables: routes, verifier predictions and the fallback policy.

Every strategy is evaluated on the same pairs from the same numbers: the candidate table's true
errors and runtimes, out-of-fold ranker scores (a model that never saw the pair's scene) and
out-of-fold verifier predictions. The fallback policy is the very function the agent's planner
calls (:func:`policies.fallback.decide`), replayed over the recorded per-candidate predictions, so
a sweep over K and thresholds costs no estimator run.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from policies.fallback import FallbackConfig, VerifiedCandidate, decide
from tools.core.metrics import pose_auc

StepPredictor = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``(pair rows (P,), routes (P, N)) → (ê_R, ê_t)``, each (P, N): the verifier's prediction of
the candidate at each step of the route, given the candidates executed before it."""


class MemoStepPredictor:
    """A :data:`StepPredictor` that computes each (pair, route) once: a policy sweep replays
    the same routes under many thresholds."""

    def __init__(self, predict: StepPredictor) -> None:
        self._predict = predict
        self._cache: dict[tuple[int, bytes], tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, rows: np.ndarray, routes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        keys = [(int(r), routes[i].tobytes()) for i, r in enumerate(rows)]
        missing = [i for i, key in enumerate(keys) if key not in self._cache]
        if missing:
            pred_R, pred_t = self._predict(rows[missing], routes[missing])
            for j, i in enumerate(missing):
                self._cache[keys[i]] = (pred_R[j], pred_t[j])
        shape = routes.shape
        out_R, out_t = np.empty(shape), np.empty(shape)
        for i, key in enumerate(keys):
            out_R[i], out_t[i] = self._cache[key]
        return out_R, out_t


@dataclass(frozen=True)
class PolicyInputs:
    """(P, N) arrays over pairs × estimators (estimator order fixed by ``estimators``).

    ``errors``: true max(e_R, e_t), 180 for failures; ``ok``: the estimator returned a pose;
    ``pred_R``/``pred_t``: verifier predictions (degrees) with every other candidate of the
    pair known (what Verifier-only selection sees); ``seconds``: estimator wall time.
    ``step_predictor``: when set, the policy replay asks it for each route step's prediction
    given only the candidates executed before (a verifier that reads its peers); ``rows``: the
    pairs' indices in the predictor's numbering (kept through :meth:`take`).
    """

    estimators: list[str]
    errors: np.ndarray
    ok: np.ndarray
    pred_R: np.ndarray
    pred_t: np.ndarray
    seconds: np.ndarray
    step_predictor: StepPredictor | None = field(default=None, compare=False)
    rows: np.ndarray | None = None

    @property
    def pair_rows(self) -> np.ndarray:
        """The pairs' indices in the step predictor's numbering."""
        return np.arange(len(self.errors)) if self.rows is None else self.rows

    def take(self, rows: np.ndarray) -> PolicyInputs:
        """The same inputs restricted to the pairs ``rows`` (indices or a boolean mask)."""
        return PolicyInputs(
            self.estimators,
            self.errors[rows],
            self.ok[rows],
            self.pred_R[rows],
            self.pred_t[rows],
            self.seconds[rows],
            self.step_predictor,
            self.pair_rows[rows],
        )

    def route_predictions(self, routes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, N) predictions of the candidate at each step of ``routes``."""
        if self.step_predictor is None:
            index = np.arange(len(routes))[:, None]
            return self.pred_R[index, routes], self.pred_t[index, routes]
        return self.step_predictor(self.pair_rows, routes)


@dataclass(frozen=True)
class StrategyOutcome:
    """Per pair: the error of the returned pose, how many estimators ran and their seconds."""

    errors: np.ndarray
    executed: np.ndarray
    seconds: np.ndarray
    # The estimator (column) whose candidate was returned, where the strategy records it.
    chosen: np.ndarray | None = None

    def take(self, pairs: np.ndarray) -> StrategyOutcome:
        """The outcome on a subset of the pairs (a boolean mask or indices)."""
        chosen = None if self.chosen is None else self.chosen[pairs]
        return StrategyOutcome(
            self.errors[pairs], self.executed[pairs], self.seconds[pairs], chosen
        )


def run_policy(inputs: PolicyInputs, routes: np.ndarray, config: FallbackConfig) -> StrategyOutcome:
    """The agent's loop per pair: run the route in order until the policy stops."""
    n_pairs, n_est = inputs.errors.shape
    errors = np.empty(n_pairs)
    executed = np.empty(n_pairs, dtype=np.int64)
    seconds = np.empty(n_pairs)
    chosen = np.empty(n_pairs, dtype=np.int64)
    step_R, step_t = inputs.route_predictions(routes)
    for p in range(n_pairs):
        verified: list[VerifiedCandidate] = []
        for step, e in enumerate(routes[p], start=1):
            verified.append(
                VerifiedCandidate(
                    estimator=inputs.estimators[e],
                    ok=bool(inputs.ok[p, e]),
                    e_R_hat=float(step_R[p, step - 1]),
                    e_t_hat=float(step_t[p, step - 1]),
                )
            )
            decision = decide(verified, config, remaining=n_est - step)
            if decision.kind != "continue":
                break
        assert decision.chosen is not None
        ran = routes[p, : len(verified)]
        chosen[p] = routes[p, decision.chosen]
        errors[p] = inputs.errors[p, chosen[p]]
        executed[p] = len(verified)
        seconds[p] = inputs.seconds[p, ran].sum()
    return StrategyOutcome(errors, executed, seconds, chosen)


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


BUDGET_GRID: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
TAU_R_GRID: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 5.0)
TAU_T_GRID: tuple[float, ...] = (2.0, 4.0, 6.0, 10.0, 20.0)
MAX_MEAN_EXECUTED = 2.0
"""The agent's compute target: at most this many estimators per pair on average."""


def policy_grid(
    budgets: Iterable[int] = BUDGET_GRID,
    tau_R: Iterable[float] = TAU_R_GRID,
    tau_t: Iterable[float] = TAU_T_GRID,
) -> list[FallbackConfig]:
    return [
        FallbackConfig(K=k, tau_R=r, tau_t=t)
        for k, r, t in itertools.product(budgets, tau_R, tau_t)
    ]


class PolicyRuns:
    """:func:`run_policy` over every pair of ``inputs`` along ``routes``, once per config.

    A pair's outcome depends on that pair alone, so the outcome on any subset of the pairs is a
    slice of the all-pairs one: a grid searched on five validation splits, the budget ablation
    and the threshold sweep all share one run per point.
    """

    def __init__(self, inputs: PolicyInputs, routes: np.ndarray) -> None:
        self.inputs = inputs
        self.routes = routes
        self._outcomes: dict[FallbackConfig, StrategyOutcome] = {}

    def __call__(self, config: FallbackConfig) -> StrategyOutcome:
        outcome = self._outcomes.get(config)
        if outcome is None:
            outcome = self._outcomes[config] = run_policy(self.inputs, self.routes, config)
        return outcome


def _best_point(
    outcomes: Sequence[StrategyOutcome], max_mean_executed: float
) -> tuple[int, float, float]:
    """(index, AUC@5, mean estimators run) of the point :func:`choose_policy` picks."""
    scored = []
    for index, outcome in enumerate(outcomes):
        auc5 = float(pose_auc(outcome.errors, (5.0,))[0])
        scored.append((auc5, float(outcome.executed.mean()), index))
    feasible = [s for s in scored if s[1] <= max_mean_executed + 1e-9]
    if feasible:
        auc5, executed, index = max(feasible, key=lambda s: (s[0], -s[1], -s[2]))
    else:
        auc5, executed, index = min(scored, key=lambda s: (s[1], -s[0], s[2]))
    return index, auc5, executed


def _runs_for(inputs: PolicyInputs, routes: np.ndarray, runs: PolicyRuns | None) -> PolicyRuns:
    if runs is None:
        return PolicyRuns(inputs, routes)
    if runs.inputs is not inputs or runs.routes is not routes:
        raise ValueError("runs were made for other inputs or routes")
    return runs


def choose_policy(
    inputs: PolicyInputs,
    routes: np.ndarray,
    grid: Sequence[FallbackConfig],
    max_mean_executed: float = MAX_MEAN_EXECUTED,
    runs: PolicyRuns | None = None,
) -> tuple[FallbackConfig, float, float]:
    """The grid point with the best AUC@5 whose mean estimators run is within the compute
    target (ties: fewer estimators, then the earlier grid point); the cheapest point when none
    is within it. Returns (config, AUC@5, mean estimators run) on ``inputs``. ``runs``: the
    memoised runs of these inputs and routes, to share with other selections."""
    if not grid:
        raise ValueError("empty policy grid")
    runs = _runs_for(inputs, routes, runs)
    index, auc5, executed = _best_point([runs(c) for c in grid], max_mean_executed)
    return grid[index], auc5, executed


def nested_policy_selection(
    inputs: PolicyInputs,
    routes: np.ndarray,
    folds: np.ndarray,
    grid: Sequence[FallbackConfig],
    max_mean_executed: float = MAX_MEAN_EXECUTED,
    runs: PolicyRuns | None = None,
) -> tuple[StrategyOutcome, dict[int, FallbackConfig]]:
    """Every fold's pairs run under the policy chosen on the other folds (validation), so the
    outcome carries no threshold tuned on the pairs it is scored on."""
    if not grid:
        raise ValueError("empty policy grid")
    runs = _runs_for(inputs, routes, runs)
    outcomes = [runs(c) for c in grid]
    n_pairs = inputs.errors.shape[0]
    errors, executed, seconds = np.empty(n_pairs), np.empty(n_pairs, np.int64), np.empty(n_pairs)
    chosen: dict[int, FallbackConfig] = {}
    for fold in np.unique(folds):
        test, train = folds == fold, folds != fold
        if not train.any():
            raise ValueError("nested policy selection needs at least two folds")
        index, _, _ = _best_point([o.take(train) for o in outcomes], max_mean_executed)
        chosen[int(fold)] = grid[index]
        held_out = outcomes[index].take(test)
        errors[test], executed[test], seconds[test] = (
            held_out.errors,
            held_out.executed,
            held_out.seconds,
        )
    return StrategyOutcome(errors, executed, seconds), chosen
