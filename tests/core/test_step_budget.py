"""The per-step work budget and the stop check inside a step (docs/solver.md, Limits)."""

import time

import numpy as np
import pytest

from dpflex.core.budget import StepBudget
from dpflex.core.control import SolveStatus, StepContext
from dpflex.core.controllers import ControlSpec
from dpflex.core.envelope import unit_freedom
from dpflex.core.errors import InvalidParameterError, RunCancelledError
from dpflex.core.mpc import MiqpController, MiqpSettings, build_choice_problem
from dpflex.core.scip_choice import ScipChoiceModel
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet

N_BUILDINGS = 300


def _step(n=N_BUILDINGS, should_stop=None, seed=3):
    fleet = make_fleet(n, seed=seed)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    drive = model.drive_c(np.full(6, 31.0), np.full(6, 700.0))
    ref = np.random.default_rng(seed).uniform(0.3, 0.6, 6) * fleet.hvac_power_kw.sum()
    ctx = StepContext(0, fleet.temp_initial_c, drive, ref,
                      unit_freedom(model, fleet.temp_initial_c, drive[0]), should_stop)
    return model, ctx


def _decide(settings, model, ctx):
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    return ctrl.decide(ctx)


class _CountingStop:
    """A stop check that says stop from its ``after``-th call on."""

    def __init__(self, after):
        self.after, self.calls = after, 0

    def __call__(self):
        self.calls += 1
        return self.calls > self.after


def test_a_spent_budget_ends_the_step_with_its_best_plan_and_a_proven_gap():
    model, ctx = _step()
    free = _decide(MiqpSettings(mip_gap=0.0, scip_max_buildings=0), model, ctx)
    limit = 3 * N_BUILDINGS * 64  # the choice problem itself costs N x S
    capped = _decide(MiqpSettings(mip_gap=0.0, scip_max_buildings=0, step_work_limit=limit),
                     model, ctx)
    assert capped.stats.status == SolveStatus.WORK_LIMIT
    assert capped.stats.extra["work_evaluations"] >= limit
    assert capped.stats.extra["work_evaluations"] < free.stats.extra["work_evaluations"]
    assert capped.stats.best_bound <= capped.stats.objective
    assert capped.stats.gap >= free.stats.gap
    assert capped.hvac_on.shape == (N_BUILDINGS,)
    # the budget counts work, not time: the same step stops at the same plan
    again = _decide(MiqpSettings(mip_gap=0.0, scip_max_buildings=0, step_work_limit=limit),
                    model, ctx)
    assert again.hvac_on.tolist() == capped.hvac_on.tolist()
    assert again.stats.objective == capped.stats.objective


def test_the_default_budget_leaves_a_step_of_the_paper_case_alone():
    model, ctx = _step(n=100)
    d = _decide(MiqpSettings(), model, ctx)
    # the heuristics' budget is far from spent; a work_limit status can only come from
    # SCIP's own work limit (its node limit), which ends every SCIP solve that runs
    assert d.stats.status != SolveStatus.WORK_LIMIT or d.stats.extra["scip_nodes"] >= 1
    assert d.stats.extra["work_evaluations"] < MiqpSettings().step_work_limit / 20


@pytest.mark.parametrize("after", [0, 1, 3, 10])
def test_a_stop_request_inside_the_step_raises_run_cancelled(after):
    stop = _CountingStop(after)
    model, ctx = _step(should_stop=stop)
    with pytest.raises(RunCancelledError, match="during the step"):
        _decide(MiqpSettings(mip_gap=0.0, scip_max_buildings=0), model, ctx)
    assert stop.calls == after + 1  # it stopped at the first True, not at the end


def test_the_step_asks_its_stop_check_between_phases():
    stop = _CountingStop(10**9)
    model, ctx = _step(should_stop=stop)
    _decide(MiqpSettings(mip_gap=0.0, scip_max_buildings=0), model, ctx)
    assert stop.calls >= 5  # building, local searches, dual iterations, pair moves


def _cancel_points(settings, n=N_BUILDINGS):
    """Where a step is cancelled when its stop check says stop from its k-th call on,
    k = 1, 2, ... until the step ends without being cancelled (the messages users see)."""
    points = []
    while True:
        stop = _CountingStop(len(points))
        model, ctx = _step(n=n, should_stop=stop)
        try:
            _decide(settings, model, ctx)
        except RunCancelledError as err:
            points.append(str(err).removeprefix("cancelled during the step (").rstrip(")"))
        else:
            return points


def test_every_phase_of_the_step_looks_at_its_budget_and_stop_check():
    # the local searches from the starts, the dual, the local search from its best
    # response, the pair moves and the local search after them each look at the budget
    # and the stop check
    points = _cancel_points(MiqpSettings(mip_gap=0.0, scip_max_buildings=0), n=30)
    assert points[:2] == ["building the step", "local search"]
    assert "dual iteration" in points and "pair moves" in points
    after_dual = len(points) - points[::-1].index("dual iteration")
    assert points[after_dual] == "local search"  # the dual's best response, repaired
    assert points.index("pair moves") > after_dual
    after_pairs = len(points) - points[::-1].index("pair moves")
    assert "local search" in points[after_pairs:]  # the pair moves' plan, repaired


def _short_step(n, should_stop=None):
    """A step of ``n`` buildings over 3 steps ahead (8 sequences each)."""
    fleet = make_fleet(n, seed=4)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    drive = model.drive_c(np.full(3, 31.0), np.full(3, 700.0))
    ref = np.random.default_rng(4).uniform(0.3, 0.6, 3) * fleet.hvac_power_kw.sum()
    ctx = StepContext(0, fleet.temp_initial_c, drive, ref,
                      unit_freedom(model, fleet.temp_initial_c, drive[0]), should_stop)
    return model, ctx


@pytest.mark.parametrize(("scip_max_buildings", "ran"), [(12, 1.0), (11, 0.0), (8, 0.0)])
def test_scip_runs_up_to_scip_max_buildings_counted_in_buildings(scip_max_buildings, ran):
    # 12 buildings, 8 sequences each, a gap the heuristics leave open: SCIP runs at 12 and
    # is skipped below (also where the 8 sequences would fit under the limit)
    model, ctx = _short_step(12)
    d = _decide(MiqpSettings(horizon_steps=3, mip_gap=0.0, scip_max_buildings=scip_max_buildings,
                             solve_time_limit_s=30.0), model, ctx)
    assert d.stats.extra["scip_ran"] == ran


def test_a_step_whose_scip_solve_ends_at_its_node_limit_says_work_limit():
    # SCIP's work limit (1 node x sequences: the root alone) ends the solve with the gap
    # open, the heuristics' budget unspent: the limit that ended it is work, not the clock;
    # the wall time reported is that of the call
    model, ctx = _short_step(12)
    settings = MiqpSettings(horizon_steps=3, mip_gap=0.0, scip_work_limit=1,
                            solve_time_limit_s=30.0)
    t0 = time.perf_counter()
    d = _decide(settings, model, ctx)
    elapsed = time.perf_counter() - t0
    assert d.stats.extra["scip_ran"] == 1.0 and d.stats.gap > 0.0
    assert d.stats.extra["work_evaluations"] < settings.step_work_limit
    assert d.stats.status == SolveStatus.WORK_LIMIT
    assert 0.0 < d.stats.wall_s <= elapsed


def test_a_stop_request_during_the_steps_scip_solve_cancels_it_there():
    # the stop check says stop from the call after the last one before SCIP: SCIP asks it
    # (after its first LP) and the step is cancelled inside SCIP
    settings = MiqpSettings(horizon_steps=3, mip_gap=0.0, solve_time_limit_s=30.0)
    for k in range(200):
        model, ctx = _short_step(12, _CountingStop(k))
        with pytest.raises(RunCancelledError) as err:
            _decide(settings, model, ctx)
        if "before SCIP" in str(err.value):
            break
    else:
        pytest.fail("the step never reached SCIP")
    model, ctx = _short_step(12, _CountingStop(k + 1))
    with pytest.raises(RunCancelledError, match=r"\(SCIP\)"):
        _decide(settings, model, ctx)


def _scip_problem():
    model, ctx = _step(n=40)
    settings = MiqpSettings()
    problem = build_choice_problem(model, ctx, settings)
    scip = ScipChoiceModel(problem.power_per_unit_kw, problem.seqs, problem.weights)
    keep = np.isfinite(problem.cost)
    incumbent = np.argmin(problem.cost, axis=1)
    return problem, scip, keep, incumbent


def test_scip_is_interrupted_when_the_stop_check_says_so():
    problem, scip, keep, incumbent = _scip_problem()
    stop = _CountingStop(0)
    with pytest.raises(RunCancelledError, match="SCIP"):
        scip.solve(problem.cost, problem.reference_kw, keep, incumbent, time_limit_s=60.0,
                   mip_gap=0.0, should_stop=stop)
    assert stop.calls == 1
    assert scip.m.getStatus() == "userinterrupt"  # stopped there, not at its time limit
    # the model stays usable: the next step solves normally
    out = scip.solve(problem.cost, problem.reference_kw, keep, incumbent, time_limit_s=5.0,
                     mip_gap=1e-3)
    assert out.choice is not None


def test_an_error_raised_by_the_stop_check_inside_scip_reaches_the_caller():
    problem, scip, keep, incumbent = _scip_problem()

    class Stopping(Exception):
        pass

    calls = []

    def stop():
        calls.append(1)
        raise Stopping("worker stopping")

    with pytest.raises(Stopping):
        scip.solve(problem.cost, problem.reference_kw, keep, incumbent, time_limit_s=60.0,
                   mip_gap=0.0, should_stop=stop)
    # SCIP stopped at the first error, not asked again until its own limits end the solve
    assert len(calls) == 1
    assert scip.m.getStatus() == "userinterrupt"


def test_step_budget_counts_and_stops():
    budget = StepBudget(10, lambda: False)
    budget.spend(4)
    assert not budget.exhausted
    budget.spend(6)
    assert budget.exhausted
    budget.check_stop("x")
    with pytest.raises(RunCancelledError, match="during the step"):
        StepBudget(10, lambda: True).check_stop("x")


@pytest.mark.parametrize("field,value", [
    ("step_work_limit", 0), ("step_work_limit", 10**11), ("step_work_limit", 1.5),
    ("solve_time_limit_s", 601.0), ("scip_work_limit", 0), ("scip_work_limit", 10**11),
    ("scip_work_limit", True), ("forecast", "crystal-ball"), ("robust_margin", 1),
])
def test_control_spec_rejects_an_unbounded_step(field, value):
    with pytest.raises(InvalidParameterError) as info:
        ControlSpec(**{field: value})
    assert info.value.parameter == field


@pytest.mark.parametrize("time_limit_s", [0.0, 0.2, 3.0])
def test_scip_gets_the_steps_remaining_time_as_its_limit_floored_at_10_ms(time_limit_s):
    # a step whose budget is nearly spent hands SCIP what is left (at least 10 ms, SCIP's
    # limit must be positive), not a second of its own
    problem, scip, keep, incumbent = _scip_problem()
    scip.solve(problem.cost, problem.reference_kw, keep, incumbent, time_limit_s=time_limit_s,
               mip_gap=1e-3)
    assert scip.m.getParam("limits/time") == pytest.approx(max(time_limit_s, 0.01), abs=1e-12)
