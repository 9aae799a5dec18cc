import pytest

from policies.fallback import FallbackConfig, VerifiedCandidate, decide

CONFIG = FallbackConfig(tau_R=0.5, tau_t=6.0, K=4)


def cand(name: str, e_R: float | None, e_t: float | None, ok: bool = True) -> VerifiedCandidate:
    return VerifiedCandidate(estimator=name, ok=ok, e_R_hat=e_R, e_t_hat=e_t)


def test_accepts_rank1_below_both_thresholds() -> None:
    decision = decide([cand("a", 0.4, 5.9)], CONFIG, remaining=3)
    assert (decision.kind, decision.chosen) == ("accept", 0)


@pytest.mark.parametrize(("e_R", "e_t"), [(0.5, 1.0), (0.1, 6.0), (2.0, 20.0)])
def test_rank1_at_or_above_a_threshold_continues(e_R: float, e_t: float) -> None:
    assert decide([cand("a", e_R, e_t)], CONFIG, remaining=3).kind == "continue"


def test_later_candidate_needs_thresholds_and_improvement_in_both() -> None:
    rank1 = cand("a", 0.6, 3.0)
    # passes thresholds, improves both -> accept
    assert decide([rank1, cand("b", 0.4, 2.0)], CONFIG, 2).kind == "accept"
    # passes thresholds, improves rotation only -> not accepted
    assert decide([rank1, cand("b", 0.4, 3.5)], CONFIG, 2).kind == "continue"


def test_passing_later_candidate_that_does_not_improve_is_not_accepted() -> None:
    # rank-1 fails only on rotation; candidate 2 passes but has larger predicted translation error
    decision = decide([cand("a", 0.7, 1.0), cand("b", 0.3, 2.0)], CONFIG, 2)
    assert decision.kind == "continue"


def test_budget_exhausted_returns_best_improving_candidate() -> None:
    candidates = [
        cand("a", 3.0, 30.0),
        cand("b", 2.0, 20.0),
        cand("c", 1.0, 10.0),
        cand("d", 0.9, 40.0),
    ]
    decision = decide(candidates, CONFIG, remaining=5)
    assert (decision.kind, decision.chosen) == ("fallback", 2)
    assert "budget K spent" in decision.reason


def test_budget_exhausted_without_improvement_returns_rank1() -> None:
    candidates = [
        cand("a", 1.0, 10.0),
        cand("b", 2.0, 5.0),
        cand("c", 0.5, 12.0),
        cand("d", 3.0, 30.0),
    ]
    decision = decide(candidates, CONFIG, remaining=0)
    assert (decision.kind, decision.chosen) == ("fallback", 0)
    assert "returning rank-1" in decision.reason


def test_route_exhausted_before_budget_falls_back() -> None:
    decision = decide([cand("a", 1.0, 10.0), cand("b", 0.8, 9.0)], CONFIG, remaining=0)
    assert (decision.kind, decision.chosen) == ("fallback", 1)
    assert "route exhausted" in decision.reason


def test_failed_candidates_are_never_accepted_and_do_not_stop_the_loop() -> None:
    assert decide([cand("a", None, None, ok=False)], CONFIG, 3).kind == "continue"
    # a failed rank-1 counts as infinitely bad: a passing working candidate improves on it
    decision = decide([cand("a", None, None, ok=False), cand("b", 0.2, 1.0)], CONFIG, 2)
    assert (decision.kind, decision.chosen) == ("accept", 1)
    # a failed later candidate with (bogus) tiny predictions is never accepted
    failed_later = cand("c", 0.0, 0.0, ok=False)
    assert decide([cand("a", 1.0, 9.0), failed_later], CONFIG, 2).kind == "continue"


def test_k1_is_rank1_always() -> None:
    config = FallbackConfig(K=1)
    decision = decide([cand("a", 10.0, 50.0)], config, remaining=8)
    assert (decision.kind, decision.chosen) == ("fallback", 0)


def test_empty_is_misuse() -> None:
    with pytest.raises(ValueError, match="at least one"):
        decide([], CONFIG, 0)
