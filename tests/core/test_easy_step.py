"""The easy-step path (dpflex.core.easy_step) against brute-force enumeration.

Claims: (1) with every building at its lowest (highest) allowed sequence, the edge plan is
optimal exactly when no building prefers to move alone; (2) the bound F(x) + Σ_j δ_j is at
most the true optimum for every reference; (3) a step the controller decides by this path
is within its gap setting of the enumerated optimum, keeps the compressor locks, and is
not taken where the edge plan is not proven.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from brute_force import assert_claims_hold, enumerate_step
from dpflex.core.compressor import CompressorLimits, CompressorState, SpellState
from dpflex.core.control import StepContext
from dpflex.core.easy_step import certify_easy_step, edge_plan, move_costs
from dpflex.core.envelope import unit_freedom
from dpflex.core.mpc import MiqpController, MiqpSettings, build_choice_problem
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet

T_STEP_H = 0.25
HORIZON = 3
SETTINGS = MiqpSettings(horizon_steps=HORIZON, mip_gap=0.0)


def _step(seed: int, n: int, *, locks: bool = False):
    rng = np.random.default_rng(seed)
    fleet = make_fleet(n, seed=seed)
    temp0 = rng.uniform(22.5, 23.5, n)
    t_out, ghi = rng.uniform(24, 34, HORIZON), rng.uniform(0, 900, HORIZON)
    model = DiscreteThermalModel.for_fleet(fleet, T_STEP_H)
    drive = model.drive_c(t_out, ghi)
    state = None
    if locks:
        limits = CompressorLimits(rng.choice([0.0, 15.0, 30.0, 45.0], n),
                                  rng.choice([0.0, 15.0, 30.0, 45.0], n))
        state = CompressorState(limits, SpellState(rng.uniform(size=n) < 0.5,
                                                   rng.choice([0.0, 15.0, 30.0], n)), T_STEP_H)
    return fleet, temp0, t_out, ghi, model, drive, state


def _ctx(model, temp0, drive, ref, state) -> StepContext:
    lock_on = None if state is None else state.locked_on
    lock_off = None if state is None else state.locked_off
    return StepContext(0, temp0, drive, np.asarray(ref, dtype=float),
                       unit_freedom(model, temp0, drive[0], lock_on, lock_off), compressor=state)


def _truth(fleet, temp0, t_out, ghi, ref, state):
    spell = None if state is None else (state.spell.hvac_on, state.spell.minutes,
                                        state.limits.min_on_minutes, state.limits.min_off_minutes)
    return enumerate_step(fleet, temp0, t_out, ghi, np.asarray(ref, dtype=float), SETTINGS,
                          T_STEP_H, spell=spell)


def _anyone_moves(model, temp0, drive, state, level_kw: float, high: bool) -> bool:
    problem = build_choice_problem(model, _ctx(model, temp0, drive, np.full(HORIZON, level_kw),
                                               state), SETTINGS)
    plan = edge_plan(problem, high)
    assert plan is not None
    return bool(move_costs(problem, plan.edge).min(axis=1).min() < 0.0)


def _boundary_level_kw(model, temp0, drive, state, high: bool) -> float:
    """The flat reference level at which the first building starts to prefer to move off
    its edge sequence (bisection; the move costs are monotone in the level)."""
    edge_side, far_side = (1e6, -1e6) if high else (-1e6, 1e6)
    assert not _anyone_moves(model, temp0, drive, state, edge_side, high)
    assert _anyone_moves(model, temp0, drive, state, far_side, high)
    for _ in range(80):
        mid = 0.5 * (edge_side + far_side)
        if _anyone_moves(model, temp0, drive, state, mid, high):
            far_side = mid
        else:
            edge_side = mid
    lo, hi = edge_side, far_side
    return 0.5 * (lo + hi)


CASES = [(seed, n, locks, high) for seed in range(8) for n in (2, 3) for locks in (False, True)
         for high in (False, True)]


@pytest.mark.parametrize(("seed", "n", "locks", "high"), CASES)
def test_the_edge_plan_is_optimal_exactly_until_a_building_prefers_to_move(seed, n, locks,
                                                                           high):
    fleet, temp0, t_out, ghi, model, drive, state = _step(seed, n, locks=locks)
    level = _boundary_level_kw(model, temp0, drive, state, high)
    # just on the edge side of the boundary: nobody moves, the edge plan is the optimum
    step = 1.0 if not high else -1.0  # [kW]: a move past the boundary gains ~ 2wP per kW
    inside, outside = level - step, level + step
    for ref_level, optimal in ((inside, True), (outside, False)):
        ref = np.full(HORIZON, ref_level)
        problem = build_choice_problem(model, _ctx(model, temp0, drive, ref, state), SETTINGS)
        plan = edge_plan(problem, high)
        truth = _truth(fleet, temp0, t_out, ghi, ref, state)
        edge_objective = problem.objective(plan.edge)
        assert plan.bound <= truth.optimum + 1e-7 * max(1.0, truth.optimum)
        if optimal:
            assert edge_objective == pytest.approx(truth.optimum, rel=1e-9)
        else:
            assert edge_objective > truth.optimum + 1e-9 * max(1.0, truth.optimum)


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("locks", [False, True])
def test_the_edge_bound_never_exceeds_the_optimum_at_any_reference(seed, locks):
    fleet, temp0, t_out, ghi, model, drive, state = _step(seed, 3, locks=locks)
    rng = np.random.default_rng(1000 + seed)
    ref = rng.uniform(-20, 3 * 5.6 + 20, HORIZON)
    problem = build_choice_problem(model, _ctx(model, temp0, drive, ref, state), SETTINGS)
    truth = _truth(fleet, temp0, t_out, ghi, ref, state)
    for high in (False, True):
        plan = edge_plan(problem, high)
        if plan is not None:
            assert plan.bound <= truth.optimum + 1e-7 * max(1.0, truth.optimum)


FAR = [(seed, n, locks, ref_kw) for seed in range(10) for n in (3, 4) for locks in (False, True)
       for ref_kw in (-40.0, 0.0, 60.0)]


@pytest.mark.parametrize(("seed", "n", "locks", "ref_kw"), FAR)
def test_a_step_decided_at_the_edge_is_the_enumerated_optimum_and_keeps_the_locks(
        seed, n, locks, ref_kw):
    fleet, temp0, t_out, ghi, model, drive, state = _step(seed, n, locks=locks)
    ref = np.full(HORIZON, ref_kw)
    ctrl = MiqpController(SETTINGS)
    ctrl.reset(model)
    decision = ctrl.decide(_ctx(model, temp0, drive, ref, state))
    truth = _truth(fleet, temp0, t_out, ghi, ref, state)
    first = tuple(decision.hvac_on.astype(int).tolist())
    if decision.stats.objective > truth.offset:
        assert_claims_hold(truth, decision.stats, first, SETTINGS.mip_gap)
    assert decision.stats.objective == pytest.approx(truth.optimum, rel=1e-9, abs=1e-9)
    if state is not None:
        locked = state.locked
        assert np.array_equal(decision.hvac_on[locked], state.spell.hvac_on[locked])


def test_the_edge_path_decides_some_far_steps_and_not_the_reachable_ones():
    decided_far, decided_mid = 0, 0
    for seed in range(10):
        fleet, temp0, t_out, ghi, model, drive, state = _step(seed, 3)
        for ref_kw, is_far in ((-40.0, True), (8.0, False)):
            ctrl = MiqpController(SETTINGS)
            ctrl.reset(model)
            d = ctrl.decide(_ctx(model, temp0, drive, np.full(HORIZON, ref_kw), state))
            hit = d.stats.extra.get("easy_step", 0.0) > 0
            decided_far += hit and is_far
            decided_mid += hit and not is_far
    assert decided_far > 0
    assert decided_mid == 0


def test_switching_the_edge_path_off_searches_every_step():
    fleet, temp0, t_out, ghi, model, drive, state = _step(0, 3)
    ctrl = MiqpController(replace(SETTINGS, easy_steps=False))
    ctrl.reset(model)
    d = ctrl.decide(_ctx(model, temp0, drive, np.full(HORIZON, -40.0), state))
    assert "easy_step" not in d.stats.extra


def test_certify_easy_step_returns_none_where_the_gap_is_not_closed():
    # a reachable reference: the edge plan is far from optimal, nothing is certified
    fleet, temp0, t_out, ghi, model, drive, state = _step(1, 3)
    problem = build_choice_problem(model, _ctx(model, temp0, drive, np.full(HORIZON, 8.0),
                                               state), SETTINGS)
    assert certify_easy_step(problem, 0.0) is None


LOOSE = replace(SETTINGS, mip_gap=5e-3)


@pytest.mark.parametrize(("seed", "n", "locks", "ref_kw"), FAR)
def test_at_a_loose_gap_the_edge_path_reports_a_true_bound_and_gap(seed, n, locks, ref_kw):
    fleet, temp0, t_out, ghi, model, drive, state = _step(seed, n, locks=locks)
    ref = np.full(HORIZON, ref_kw)
    ctrl = MiqpController(LOOSE)
    ctrl.reset(model)
    decision = ctrl.decide(_ctx(model, temp0, drive, ref, state))
    truth = _truth(fleet, temp0, t_out, ghi, ref, state)
    if decision.stats.objective > truth.offset:
        assert_claims_hold(truth, decision.stats, tuple(decision.hvac_on.astype(int).tolist()),
                           LOOSE.mip_gap)


def test_at_a_loose_gap_the_edge_path_decides_more_far_steps_than_at_gap_zero():
    fired = {0.0: 0, LOOSE.mip_gap: 0}
    for seed, n, locks, ref_kw in FAR:
        fleet, temp0, t_out, ghi, model, drive, state = _step(seed, n, locks=locks)
        for settings in (SETTINGS, LOOSE):
            ctrl = MiqpController(settings)
            ctrl.reset(model)
            d = ctrl.decide(_ctx(model, temp0, drive, np.full(HORIZON, ref_kw), state))
            fired[settings.mip_gap] += d.stats.extra.get("easy_step", 0.0) > 0
    assert fired[LOOSE.mip_gap] > fired[0.0] > 0
