"""The per-step lower bounds and pruning are valid on problems small enough to enumerate."""

import itertools
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from pyscipopt import Model, quicksum

from dpflex.core.choice_problem import ChoiceProblem
from dpflex.core.control import StepContext
from dpflex.core.envelope import unit_freedom
from dpflex.core.lagrangian import DualResult, _smoothed_dual, dual_value, lagrangian_dual
from dpflex.core.mpc import (
    MiqpSettings,
    build_choice_problem,
    local_search,
    pair_search,
    surviving_sequences,
)
from dpflex.core.scip_choice import ScipChoiceModel
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet


def _problem(seed, n=4, horizon=3, fleet_seed=None):
    rng = np.random.default_rng(seed)
    fleet = make_fleet(n, seed=seed if fleet_seed is None else fleet_seed)
    model = DiscreteThermalModel.for_fleet(fleet, 0.25)
    temps = rng.uniform(22.5, 23.5, n)
    drive = model.drive_c(rng.uniform(24, 34, horizon), rng.uniform(0, 900, horizon))
    ref = rng.uniform(0, n * 5.6, horizon)
    ctx = StepContext(0, temps, drive, ref, unit_freedom(model, temps, drive[0]))
    return build_choice_problem(model, ctx, MiqpSettings(horizon_steps=horizon))


def _optimum(problem):
    n, n_seq = problem.cost.shape
    best, arg = np.inf, None
    for combo in itertools.product(range(n_seq), repeat=n):
        c = np.array(combo)
        if np.all(np.isfinite(problem.cost[np.arange(n), c])):
            v = problem.objective(c)
            if v < best:
                best, arg = v, c
    return best, arg


@pytest.mark.parametrize("seed", range(6))
def test_lagrangian_bound_is_below_the_enumerated_optimum(seed):
    problem = _problem(seed)
    best, arg = _optimum(problem)
    start = local_search(problem, np.argmin(problem.cost, axis=1))
    err = problem.aggregate_kw(start) - problem.reference_kw
    at_start, _, _ = dual_value(problem, 2 * problem.weights * err)
    dual = lagrangian_dual(problem, 2 * problem.weights * err,
                           scale=problem.objective(start) - problem.offset)
    assert dual.bound <= best + 1e-9 * max(1.0, best)
    assert dual.bound >= at_start - 1e-9  # never worse than the Frank-Wolfe bound it starts at
    # any price vector gives a valid bound
    for prices in np.random.default_rng(seed).normal(0, 50, (20, problem.seqs.shape[1])):
        assert dual_value(problem, prices)[0] <= best + 1e-9 * max(1.0, best)
    # reduced-cost fixing never removes an optimal sequence
    keep = surviving_sequences(problem, start, dual)
    assert keep[np.arange(len(arg)), arg].all()


@pytest.mark.parametrize("seed", range(6))
def test_pruning_keeps_every_plan_better_than_the_incumbent_and_removes_what_cannot_be(seed):
    # surviving_sequences: a sequence whose comfort cost alone exceeds the incumbent's
    # avoidable objective is out, and so is one whose Lagrangian lower bound g(λ) + rc_js
    # (rc_js: how much dearer s is than j's best response at the prices, priced as
    # c_js + Σ_t λ_t P_j seq_s(t)) exceeds the incumbent; every plan better than the
    # incumbent (brute force) keeps all its sequences. Duals: climbed, and the Frank-Wolfe
    # prices of the start alone (what a spent budget leaves), whose bound is weak
    problem = _problem(seed)
    n, n_seq = problem.cost.shape
    rows = np.arange(n)
    start = np.argmin(problem.cost, axis=1)
    incumbent = local_search(problem, start)
    upper = problem.objective(incumbent)
    prices = 2 * problem.weights * (problem.aggregate_kw(start) - problem.reference_kw)
    value, best_response, _ = dual_value(problem, prices)
    at_start = DualResult(value, prices, best_response, 1)
    climbed = lagrangian_dual(problem, prices, scale=problem.objective(start) - problem.offset)
    plans = np.array(list(itertools.product(range(n_seq), repeat=n)))
    better = [p for p in plans if np.all(np.isfinite(problem.cost[rows, p]))
              and problem.objective(p) < upper]
    margin = 1e-6 * max(1.0, upper)
    comfort_out = problem.cost > upper - problem.offset + margin
    comfort_in = problem.cost < upper - problem.offset - margin
    # the comfort test alone (no dual)
    keep = surviving_sequences(problem, incumbent, None)
    assert not keep[comfort_out].any() and keep[comfort_in].all()
    for dual in (climbed, at_start):
        keep = surviving_sequences(problem, incumbent, dual)
        assert keep[rows, incumbent].all()
        for plan in better:
            assert keep[rows, plan].all(), plan
        priced = problem.cost + problem.power_per_unit_kw[:, None] * (problem.seqs @ dual.prices)
        lower = dual.bound + priced - priced.min(axis=1, keepdims=True)
        assert not keep[comfort_out].any()
        assert not keep[lower > upper + margin].any()
        assert keep[comfort_in & (lower < upper - margin)].all()

def _relaxation_upper(problem):
    """An upper bound on the convex relaxation's optimum (each building a fractional mix of
    its allowed sequences): the exact objective of the point SCIP finds for that continuous
    problem, modelled here from the definition and not through ScipChoiceModel."""
    n, n_seq = problem.cost.shape
    power, seqs, ref, w = (problem.power_per_unit_kw, problem.seqs, problem.reference_kw,
                           problem.weights)
    allowed = np.isfinite(problem.cost)
    m = Model()
    m.hideOutput()
    m.setParam("numerics/feastol", 1e-9)
    x = [[m.addVar(lb=0.0, ub=1.0 if allowed[j, s] else 0.0) for s in range(n_seq)]
         for j in range(n)]
    for j in range(n):
        m.addCons(quicksum(x[j]) == 1)
    etas = []
    for t in range(len(ref)):
        err = m.addVar(lb=None)
        m.addCons(quicksum(float(power[j] * seqs[s, t]) * x[j][s]
                           for j in range(n) for s in range(n_seq)) - float(ref[t]) == err)
        etas.append(m.addVar(lb=0.0))
        m.addCons(etas[-1] >= float(w[t]) * err * err)
    m.setObjective(quicksum(etas) + quicksum(float(problem.cost[j, s]) * x[j][s]
                                             for j in range(n) for s in range(n_seq)
                                             if allowed[j, s]))
    m.optimize()
    mix = np.clip([[m.getVal(v) for v in row] for row in x], 0.0, None)
    mix /= mix.sum(axis=1, keepdims=True)  # exactly feasible: its objective is an upper bound
    agg = power @ (mix @ seqs)
    return float(w @ (agg - ref) ** 2 + np.where(allowed, problem.cost, 0.0).ravel() @ mix.ravel()
                 + problem.offset)


UNEVEN_WEIGHTS = np.array([3.0, 1.0, 0.5])
"""w_t Q other than 1 on each step (with 1 the w of g(λ)'s -λ²/(4 w) multiplies or divides
alike)."""


@pytest.mark.parametrize("seed", range(6))
def test_the_dual_climbs_to_the_convex_relaxation_bound(seed):
    # the dual's maximum is the convex relaxation's optimum, and the climb ends within
    # τ_last N log S <= scale / 1000 of it (lagrangian_dual): from the incumbent's prices
    # (far below: the Frank-Wolfe bound) the bound reached is that close to the relaxation
    problem = _problem(seed)
    if seed % 2:
        problem = replace(problem, weights=UNEVEN_WEIGHTS)
    start = local_search(problem, np.argmin(problem.cost, axis=1))
    err = problem.aggregate_kw(start) - problem.reference_kw
    scale = problem.objective(start) - problem.offset
    dual = lagrangian_dual(problem, 2 * problem.weights * err, scale=scale)
    relaxed = _relaxation_upper(problem)
    assert dual.bound <= relaxed + 1e-9 * max(1.0, relaxed)  # weak duality, relaxation too
    assert dual.bound >= relaxed - 1e-3 * scale
    # the best response is the one to the prices returned
    np.testing.assert_array_equal(dual.best_response, dual_value(problem, dual.prices)[1])
    assert dual_value(problem, dual.prices)[0] == pytest.approx(dual.bound, rel=1e-12)


@pytest.mark.parametrize("tau", [2.0, 0.05])
@pytest.mark.parametrize("seed", range(3))
def test_the_smoothed_dual_is_a_close_lower_bound_with_its_own_slope_and_curvature(seed, tau):
    # g - τ N log S <= g_τ <= g (lagrangian_dual), and the gradient and Hessian returned are
    # those of g_τ (central differences of the value and of the gradient)
    problem = replace(_problem(seed), weights=UNEVEN_WEIGHTS)
    n, n_seq = problem.cost.shape
    rng = np.random.default_rng(seed)
    h = 1e-5
    for prices in rng.normal(0.0, 5.0, (5, problem.seqs.shape[1])):
        exact = dual_value(problem, prices)[0]
        value, grad, hess = _smoothed_dual(problem, prices, tau)
        assert exact - tau * n * np.log(n_seq) - 1e-9 <= value <= exact + 1e-9
        for t, step in enumerate(np.eye(len(prices)) * h):
            up, grad_up, _ = _smoothed_dual(problem, prices + step, tau)
            down, grad_down, _ = _smoothed_dual(problem, prices - step, tau)
            assert grad[t] == pytest.approx((up - down) / (2 * h), rel=1e-5, abs=1e-5)
            np.testing.assert_allclose(hess[:, t], (grad_up - grad_down) / (2 * h),
                                       rtol=1e-4, atol=1e-4)


def test_the_dual_of_a_one_unit_step_reaches_its_hand_computed_maximum():
    # one 2 kW unit, one step, reference 1 kW, no comfort cost: every plan misses by 1 kW
    # (objective 1), the relaxation runs it half the step (0). g(λ) = -λ - λ²/4 + min(0, 2λ)
    # is largest (0) at λ = 0; the all-OFF incumbent prices λ = 2 (0 - 1) = -2, g = -3
    problem = ChoiceProblem(np.array([[0.0], [1.0]]), np.array([2.0]), np.zeros((1, 2)), 0.0,
                            np.array([1.0]), np.array([1.0]))
    value, best_response, aggregate_kw = dual_value(problem, np.array([-2.0]))
    assert value == pytest.approx(-3.0, rel=1e-12)
    # at λ = -2 running costs -4 < 0: the best response is ON, drawing 2 kW
    assert best_response.tolist() == [1] and aggregate_kw.tolist() == [2.0]
    dual = lagrangian_dual(problem, np.array([-2.0]), scale=1.0)
    assert -1e-3 <= dual.bound <= 1e-12
    assert abs(dual.prices[0]) <= 0.1


@pytest.mark.parametrize("seed", range(4))
def test_pair_search_never_worsens_a_plan(seed):
    problem = _problem(seed, n=6)
    start = np.argmin(problem.cost, axis=1)
    better = pair_search(problem, start, np.zeros(problem.seqs.shape[1]))
    assert problem.objective(better) <= problem.objective(start) + 1e-9


def test_a_reused_scip_model_solves_each_step_like_a_fresh_one():
    problems = [_problem(seed, fleet_seed=7) for seed in (10, 11, 12)]  # one fleet, 3 steps
    p0 = problems[0]
    reused = ScipChoiceModel(p0.power_per_unit_kw, p0.seqs, p0.weights)
    for problem in problems:
        keep = np.isfinite(problem.cost)
        start = np.argmin(problem.cost, axis=1)
        fresh = ScipChoiceModel(problem.power_per_unit_kw, problem.seqs, problem.weights)
        a = reused.solve(problem.cost, problem.reference_kw, keep, start, time_limit_s=10,
                         mip_gap=0.0)
        b = fresh.solve(problem.cost, problem.reference_kw, keep, start, time_limit_s=10,
                        mip_gap=0.0)
        best, _ = _optimum(problem)
        assert a.status == b.status == "optimal"
        assert problem.objective(a.choice) == pytest.approx(best, rel=1e-6)
        assert problem.objective(b.choice) == pytest.approx(best, rel=1e-6)


def _thirty_buildings_step() -> tuple[DiscreteThermalModel, StepContext]:
    """The first step of a 30-building fleet on a hot, sunny hour (10-min steps)."""
    fleet = make_fleet(30, seed=3)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    drive = model.drive_c(np.full(6, 31.0), np.linspace(200, 800, 6))
    ctx = StepContext(0, fleet.temp_initial_c, drive, np.full(6, 60.0),
                      unit_freedom(model, fleet.temp_initial_c, drive[0]))
    return model, ctx


@pytest.mark.parametrize("pool", [ThreadPoolExecutor, ProcessPoolExecutor])
def test_per_building_subproblems_give_the_same_problem_through_an_executor(pool):
    model, ctx = _thirty_buildings_step()
    serial = build_choice_problem(model, ctx, MiqpSettings())
    with pool(max_workers=2) as executor:
        chunked = build_choice_problem(model, ctx, MiqpSettings(), executor, chunk_buildings=7)
    np.testing.assert_array_equal(serial.cost, chunked.cost)
    assert serial.offset == chunked.offset


def test_a_fleet_larger_than_a_chunk_without_an_executor_is_built_in_process():
    # chunk_buildings only matters with an executor: without one the fleet is built in one
    # piece whatever its size (here 30 buildings, chunks of 7)
    model, ctx = _thirty_buildings_step()
    serial = build_choice_problem(model, ctx, MiqpSettings())
    small_chunks = build_choice_problem(model, ctx, MiqpSettings(), None, chunk_buildings=7)
    np.testing.assert_array_equal(serial.cost, small_chunks.cost)
    assert serial.offset == small_chunks.offset


def test_the_step_problem_blocks_moves_as_max_blocks_says():
    # 4 steps in at most 2 blocks: the applied step is a block of its own, the other three
    # one block, so each building chooses among 4 sequences (16 without blocking)
    problem = _problem(0, n=3, horizon=4)
    assert problem.seqs.shape == (16, 4)
    fleet = make_fleet(3, seed=0)
    model = DiscreteThermalModel.for_fleet(fleet, 0.25)
    temps = np.full(3, 23.0)
    drive = model.drive_c(np.full(4, 30.0), np.full(4, 500.0))
    ctx = StepContext(0, temps, drive, np.full(4, 5.0), unit_freedom(model, temps, drive[0]))
    blocked = build_choice_problem(model, ctx, MiqpSettings(horizon_steps=4, max_blocks=2))
    assert sorted(map(tuple, blocked.seqs.astype(int).tolist())) == [
        (0, 0, 0, 0), (0, 1, 1, 1), (1, 0, 0, 0), (1, 1, 1, 1)]
