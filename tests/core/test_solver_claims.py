"""The MIQP step's reported objective, bound, gap and status, checked against brute force.

Every instance is small enough (3-4 buildings, 3 steps ahead) to enumerate every on/off
plan, with the objective (docs/model.md, Control problem) written out here again from the
zero-order-hold physics (docs/model.md, Thermal model; not through the solver's code). The steps
are solved under limits that do NOT reach optimality on some of them: the decomposition
path alone (SCIP skipped), a work budget spent (both deterministic) or SCIP stopped at a
loose gap. The
claims checked on every instance:

- the reported bound is at most the true optimum, which is at most the reported objective;
- the reported objective is reached by a plan that starts with the applied decision;
- the reported gap is at least the true gap, and equals (objective - bound) / (objective
  - unavoidable comfort cost);
- a step reported OPTIMAL is within its gap tolerance of the true optimum (at tolerance 0:
  equal to it); a step reported TIME_LIMIT has a gap above the tolerance.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from brute_force import Enumerated, assert_claims_hold, enumerate_step
from dpflex.core.control import SolveStatus, StepContext, StepStats
from dpflex.core.envelope import unit_freedom
from dpflex.core.mpc import MiqpController, MiqpSettings, build_choice_problem
from dpflex.core.sequences import ComfortWeights
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet

T_STEP_H = 0.25
HORIZON_STEPS = 3


def solve_enumerable_step(seed: int, n: int, settings: MiqpSettings, *,
                          temp_range_c: tuple[float, float] = (22.5, 23.5),
                          comfort_best_reference: bool = False,
                          ) -> tuple[Enumerated, StepStats, tuple[int, ...]]:
    """One random step (seeded) solved by the controller and by brute force.

    ``comfort_best_reference``: the reference is the power the comfort-best plan draws
    (instead of a random one)."""
    rng = np.random.default_rng(seed)
    fleet = make_fleet(n, seed=seed)
    temp0 = rng.uniform(*temp_range_c, n)
    t_out = rng.uniform(24, 34, HORIZON_STEPS)
    ghi = rng.uniform(0, 900, HORIZON_STEPS)
    ref = rng.uniform(0, n * 5.6, HORIZON_STEPS)
    model = DiscreteThermalModel.for_fleet(fleet, T_STEP_H)
    drive = model.drive_c(t_out, ghi)
    if comfort_best_reference:
        ctx = StepContext(0, temp0, drive, ref, unit_freedom(model, temp0, drive[0]))
        problem = build_choice_problem(model, ctx, settings)
        ref = problem.aggregate_kw(np.argmin(problem.cost, axis=1))
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    decision = ctrl.decide(StepContext(0, temp0, drive, ref, unit_freedom(model, temp0, drive[0])))
    truth = enumerate_step(fleet, temp0, t_out, ghi, ref, settings, T_STEP_H)
    return truth, decision.stats, tuple(decision.hvac_on.astype(int).tolist())


DECOMPOSITION_ONLY = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, scip_max_buildings=0)
"""SCIP skipped: the Lagrangian bound and the local and pair searches alone decide the step
(deterministic: no time limit is involved)."""

INSTANCES = [(seed, n) for n in (3, 4) for seed in range(20)]


@pytest.mark.parametrize(("seed", "n"), INSTANCES)
def test_decomposition_path_reports_a_true_bound_and_gap_on_enumerated_steps(seed, n):
    truth, stats, first = solve_enumerable_step(seed, n, DECOMPOSITION_ONLY)
    assert_claims_hold(truth, stats, first, DECOMPOSITION_ONLY.mip_gap)


def test_the_enumerated_steps_include_some_the_decomposition_path_does_not_solve():
    # The claims above are only tested where a step is left unsolved: these instances must
    # include such steps (if the heuristics get better, choose harder instances).
    unsolved = []
    for seed, n in INSTANCES:
        truth, stats, _ = solve_enumerable_step(seed, n, DECOMPOSITION_ONLY)
        if stats.objective > truth.optimum * (1 + 1e-6):
            unsolved.append((seed, n))
    assert len(unsolved) >= 4, unsolved


@pytest.mark.parametrize("work_limit", [64, 400, 2_000])
@pytest.mark.parametrize("seed", range(12))
def test_a_step_stopped_by_its_work_budget_reports_a_true_bound_and_gap(seed, work_limit):
    # a budget of a few hundred sequence evaluations stops the searches and the dual
    # early (deterministically): the step keeps its best plan and a proven bound
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0,
                            step_work_limit=work_limit)
    truth, stats, first = solve_enumerable_step(seed, 4, settings)
    assert_claims_hold(truth, stats, first, 0.0)
    spent = stats.extra["work_evaluations"] >= work_limit
    if stats.status != SolveStatus.OPTIMAL:
        assert stats.status == (SolveStatus.WORK_LIMIT if spent else SolveStatus.TIME_LIMIT)
    if work_limit <= 400:  # these budgets run out on every one of these instances
        assert spent


def test_the_work_budget_leaves_some_enumerated_steps_unsolved():
    unsolved = []
    for seed in range(12):
        settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, step_work_limit=64)
        truth, stats, _ = solve_enumerable_step(seed, 4, settings)
        if stats.objective > truth.optimum * (1 + 1e-6):
            unsolved.append(seed)
    assert len(unsolved) >= 3, unsolved


@pytest.mark.parametrize("mip_gap", [0.05, 0.3])
@pytest.mark.parametrize("seed", range(12))
def test_scip_stopped_at_a_loose_gap_reports_a_true_bound_and_gap(seed, mip_gap):
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=mip_gap, solve_time_limit_s=10.0)
    truth, stats, first = solve_enumerable_step(seed, 4, settings)
    assert_claims_hold(truth, stats, first, mip_gap)


@pytest.mark.parametrize("seed", range(6))
def test_scip_at_gap_zero_finds_and_proves_the_enumerated_optimum(seed):
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0)
    truth, stats, first = solve_enumerable_step(seed, 4, settings)
    assert_claims_hold(truth, stats, first, 0.0)
    assert stats.status == SolveStatus.OPTIMAL
    assert stats.objective == pytest.approx(truth.optimum, rel=1e-9)
    assert truth.best_by_first[first] == pytest.approx(truth.optimum, rel=1e-9)


def test_claims_hold_with_other_first_step_and_comfort_weights():
    settings = replace(DECOMPOSITION_ONLY, first_step_weight=3.0,
                       comfort=ComfortWeights(2.0, 1e3, 1e3))
    truth, stats, first = solve_enumerable_step(5, 3, settings)
    assert_claims_hold(truth, stats, first, 0.0)
    base, _, _ = solve_enumerable_step(5, 3, DECOMPOSITION_ONLY)
    assert truth.optimum != pytest.approx(base.optimum)  # the weights change the problem


@pytest.mark.parametrize("seed", range(3))
def test_scip_at_gap_zero_reports_the_optimum_with_a_tracking_weight_other_than_one(seed):
    # Q = 0.4 and a first-step multiplier 3: the applied step weighs 1.2, the others 0.4
    # (brute force writes w_t Q out again); every other test runs with Q = 1, where
    # "w_1 = multiplier" and "w_1 = multiplier x Q" agree
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0,
                            tracking_weight_per_kw2=0.4, first_step_weight=3.0)
    truth, stats, first = solve_enumerable_step(seed, 3, settings)
    assert_claims_hold(truth, stats, first, 0.0)
    assert stats.status == SolveStatus.OPTIMAL
    assert stats.objective == pytest.approx(truth.optimum, rel=1e-9)


def test_scip_solves_the_steps_at_the_end_of_a_run_with_the_shorter_horizon():
    # at the end of a profile the horizon shrinks (3 steps, then 2, then 1; and here grows
    # again, the previous plan then padded to start the search): one controller, SCIP at
    # gap 0 on every step, each step's objective the brute-force optimum of its own horizon
    # (a SCIP model is kept per horizon length)
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0)
    rng = np.random.default_rng(4)
    fleet = make_fleet(3, seed=4)
    model = DiscreteThermalModel.for_fleet(fleet, T_STEP_H)
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    ran = []
    for horizon in (3, 2, 3, 1, 3):
        temp0 = rng.uniform(22.5, 23.5, 3)
        t_out, ghi = rng.uniform(24, 34, horizon), rng.uniform(0, 900, horizon)
        ref = rng.uniform(0, 3 * 5.6, horizon)
        drive = model.drive_c(t_out, ghi)
        stats = ctrl.decide(StepContext(0, temp0, drive, ref,
                                        unit_freedom(model, temp0, drive[0]))).stats
        truth = enumerate_step(fleet, temp0, t_out, ghi, ref, settings, T_STEP_H)
        assert stats.status == SolveStatus.OPTIMAL
        assert stats.objective == pytest.approx(truth.optimum, rel=1e-9)
        ran.append(stats.extra["scip_ran"])
    assert ran[:2] == [1.0, 1.0]  # SCIP ran on a 3-step and then a 2-step horizon


LOW_PENALTY = ComfortWeights(0.1, 1.0, 1.0)
"""Band penalties low enough that tracking would take a unit out of its band on the applied
step: only the applied-step rule keeps it inside."""


@pytest.mark.parametrize("scip", [True, False], ids=["scip", "decomposition-only"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 9, 10])
def test_claims_hold_where_only_the_applied_step_rule_keeps_units_in_their_band(seed, scip):
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0,
                            comfort=LOW_PENALTY, scip_max_buildings=2000 if scip else 0)
    truth, stats, first = solve_enumerable_step(seed, 3, settings, temp_range_c=(22.3, 23.7))
    assert truth.optimum > truth.optimum_without_rule * (1 + 1e-9)  # the rule binds here
    assert_claims_hold(truth, stats, first, 0.0)
    if scip:
        assert stats.objective == pytest.approx(truth.optimum, rel=1e-9)


@pytest.mark.parametrize("scip", [True, False], ids=["scip", "decomposition-only"])
@pytest.mark.parametrize("seed", [0, 1])
def test_a_step_with_nothing_avoidable_reports_gap_zero_and_optimal(seed, scip):
    # the reference is what the comfort-best plan draws: the optimum is the unavoidable
    # comfort cost alone (brute force), so the gap (objective - bound) / (objective -
    # unavoidable) is 0/0 and reported 0, the step optimal
    settings = MiqpSettings(horizon_steps=HORIZON_STEPS, mip_gap=0.0, solve_time_limit_s=10.0,
                            scip_max_buildings=2000 if scip else 0)
    truth, stats, first = solve_enumerable_step(seed, 3, settings, comfort_best_reference=True)
    assert truth.optimum == pytest.approx(truth.offset, rel=1e-12)
    assert stats.objective == pytest.approx(truth.offset, rel=1e-12)
    assert truth.best_by_first[first] == pytest.approx(truth.offset, rel=1e-12)
    assert stats.gap == 0.0
    assert stats.status == SolveStatus.OPTIMAL
    assert stats.extra["scip_ran"] == 0.0  # nothing left for SCIP to close
