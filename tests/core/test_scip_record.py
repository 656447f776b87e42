"""What SCIP did at a step, as the step record says it: checked on enumerable steps against
brute force (the true optimum), so that "improved" and "certified" cannot be made up."""

from __future__ import annotations

import pytest
from test_solver_claims import HORIZON_STEPS, solve_enumerable_step

from dpflex.core.control import SolveStatus
from dpflex.core.mpc import MiqpSettings

SEEDS = range(16)
AT_GAP_ZERO = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0)


def _records() -> list[tuple[float, dict[str, float], SolveStatus, float]]:
    out = []
    for seed in SEEDS:
        truth, stats, _ = solve_enumerable_step(seed, 4, AT_GAP_ZERO)
        out.append((truth.optimum, stats.extra, stats.status, stats.objective))
    return out


def test_scip_is_said_to_improve_exactly_when_it_beat_the_heuristics_plan() -> None:
    records = _records()
    improved_somewhere = False
    for optimum, extra, status, objective in records:
        heuristic = extra["heuristic_objective"]
        assert heuristic >= optimum * (1 - 1e-9)
        assert objective == pytest.approx(optimum, rel=1e-9)  # gap 0, 10 s: SCIP solves it
        if heuristic > optimum * (1 + 1e-9):  # the heuristics missed it: only SCIP found it
            assert extra["scip_ran"] == 1.0 and extra["scip_improved"] == 1.0
            improved_somewhere = True
        else:
            assert extra["scip_improved"] == 0.0
        assert status == SolveStatus.OPTIMAL
    assert improved_somewhere, "no enumerated step where SCIP had to improve the plan"


def test_scip_is_said_to_certify_only_the_steps_it_ran_and_proved() -> None:
    records = _records()
    for _optimum, extra, _status, _objective in records:
        assert extra["scip_certified"] <= extra["scip_ran"]
        if extra["scip_ran"] == 1.0:
            assert extra["scip_certified"] == 1.0  # gap 0 within 10 s: proved
    assert sum(extra["scip_ran"] for _o, extra, _s, _ob in records) > 0


@pytest.mark.parametrize("mip_gap", [0.05, 0.3])
def test_scip_stopped_at_a_loose_gap_is_said_to_certify_what_it_proved(mip_gap) -> None:
    # at a loose gap SCIP stops at its gap limit, not at "optimal": that is proved too
    # (within the tolerance, brute force), and said so
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=mip_gap, solve_time_limit_s=10.0)
    ran = 0
    for seed in range(12):
        truth, stats, _ = solve_enumerable_step(seed, 4, settings)
        if stats.extra["scip_ran"] == 1.0:
            ran += 1
            assert stats.extra["scip_certified"] == 1.0
            assert stats.objective <= truth.optimum + mip_gap * (stats.objective - truth.offset)
    assert ran > 0
