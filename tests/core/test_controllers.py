import numpy as np
import pytest

from brute_force import assert_claims_hold, enumerate_step
from dpflex.core.control import SolveStatus, StepContext
from dpflex.core.envelope import flexibility_envelope_kw, unit_freedom
from dpflex.core.greedy import GreedyController, priority_stack_on
from dpflex.core.mpc import (
    MiqpController,
    MiqpSettings,
    build_choice_problem,
    local_search,
    nearest_sequence,
)
from dpflex.core.sequences import ComfortWeights, block_lengths, candidate_sequences
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet


def _context(model, temp_c, t_out, ghi, ref, step=0):
    drive = model.drive_c(t_out, ghi)
    return StepContext(step, np.asarray(temp_c, float), drive, np.asarray(ref, float),
                       unit_freedom(model, temp_c, drive[0]))


def test_envelope_classifies_units_by_what_one_step_does():
    fleet = make_fleet(3, seed=0)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    drive = model.drive_c(30.0, 600.0)
    # hot unit must be ON, cold unit must be OFF, middle unit free
    temps = np.array([23.49, 22.55, 23.0])
    f = unit_freedom(model, temps, drive)
    assert f.must_on.tolist() == [True, False, False]
    assert f.must_off.tolist() == [False, True, False]
    lo, hi = flexibility_envelope_kw(model, temps, drive)
    p = fleet.hvac_power_kw
    assert lo == pytest.approx(p[0])
    assert hi == pytest.approx(p[0] + p[2])


def test_priority_stack_turns_on_hottest_free_units_while_it_helps():
    power = np.array([5.0, 5.0, 5.0, 5.0])
    temps = np.array([23.0, 23.4, 22.8, 23.2])
    must_on = np.array([False, False, False, False])
    free = np.array([True, True, True, True])
    on = priority_stack_on(power, temps, must_on, free, reference_kw=12.0)
    # hottest first: 1 (23.4), then 3 (23.2); a third unit would overshoot by 3 > 2
    assert on.tolist() == [False, True, False, True]
    on = priority_stack_on(power, temps, np.array([False, False, True, False]),
                           np.array([True, True, False, True]), reference_kw=0.0)
    assert on.tolist() == [False, False, True, False]


def test_block_lengths_keep_short_horizons_free_and_block_long_ones():
    assert block_lengths(6) == (1,) * 6
    assert block_lengths(12) == (1, 1, 1, 1, 2, 2, 2, 2)
    blocks = block_lengths(24)
    assert sum(blocks) == 24 and len(blocks) == 8 and blocks[0] == 1
    seqs = candidate_sequences(3)
    assert seqs.shape == (8, 3)
    assert len({tuple(r) for r in seqs}) == 8


def test_miqp_refuses_to_decide_before_reset():
    fleet = make_fleet(2, seed=0)
    model = DiscreteThermalModel.for_fleet(fleet, 0.25)
    ctx = _context(model, [23.0, 23.0], np.full(3, 30.0), np.full(3, 500.0), np.full(3, 5.0))
    with pytest.raises(RuntimeError, match=r"reset\(\) must be called before decide\(\)"):
        MiqpController(MiqpSettings(horizon_steps=3)).decide(ctx)


def test_the_shifted_plan_starts_from_the_hamming_nearest_blocked_sequence():
    # 4 steps in 2 blocks: 0000, 0111, 1000, 1111; a shifted plan 0110 is one step from
    # 0111, two from 0000, three from 1000 and 1111
    seqs = candidate_sequences(4, 2)
    wanted = np.array([[0, 1, 1, 0], [1, 0, 0, 1], [1, 1, 1, 1]], dtype=float)
    nearest = [tuple(r) for r in seqs[nearest_sequence(seqs, wanted)].astype(int).tolist()]
    assert nearest == [(0, 1, 1, 1), (1, 0, 0, 0), (1, 1, 1, 1)]


@pytest.mark.parametrize("t_out_range_c", [(22.0, 34.0), (12.0, 20.0)])  # day; cool night
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_miqp_step_matches_brute_force_enumeration(seed, t_out_range_c):
    rng = np.random.default_rng(seed)
    fleet = make_fleet(3, seed=seed)
    horizon = 3
    t_step_h = 0.25
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    temps0 = rng.uniform(22.4, 23.6, 3)  # some start outside the band or next to its edges
    t_out = rng.uniform(*t_out_range_c, horizon)
    ghi = rng.uniform(0, 900, horizon)
    ref = rng.uniform(0, 3 * 5.6, horizon)
    settings = MiqpSettings(horizon_steps=horizon, solve_time_limit_s=10.0, mip_gap=0.0,
                            comfort=ComfortWeights(1.0, 1e3, 1e3), first_step_weight=2.0)
    truth = enumerate_step(fleet, temps0, t_out, ghi, ref, settings, t_step_h)
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    decision = ctrl.decide(_context(model, temps0, t_out, ghi, ref))
    first = tuple(decision.hvac_on.astype(int).tolist())
    assert_claims_hold(truth, decision.stats, first, 0.0)
    assert decision.stats.objective == pytest.approx(truth.optimum, rel=1e-9, abs=1e-9)
    assert decision.stats.status == SolveStatus.OPTIMAL
    assert decision.stats.best_bound >= truth.optimum - 1e-6 * max(1.0, abs(truth.optimum))
    # the applied decision starts an optimal plan
    assert truth.best_by_first[first] == pytest.approx(truth.optimum, rel=1e-9, abs=1e-9)


def test_miqp_at_time_limit_returns_its_best_incumbent_with_a_true_gap():
    # SCIP does not close this 60-building step in 60 s (measured), let alone in 10 ms:
    # the step ends at its time limit, whatever the machine
    fleet = make_fleet(60, seed=5)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    rng = np.random.default_rng(5)
    ref = rng.uniform(50, 250, 6)
    settings = MiqpSettings(solve_time_limit_s=0.01, mip_gap=0.0)
    ctx = _context(model, fleet.temp_initial_c, np.full(6, 31.0), np.full(6, 700.0), ref)
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    d = ctrl.decide(ctx)
    assert d.hvac_on.shape == (60,) and d.hvac_on.dtype == bool
    assert d.stats.status == SolveStatus.TIME_LIMIT
    problem = build_choice_problem(model, ctx, settings)
    objective, bound = d.stats.objective, d.stats.best_bound
    assert d.stats.gap > 0.0
    assert d.stats.gap == pytest.approx((objective - bound) / (objective - problem.offset),
                                        rel=1e-9)
    assert d.stats.extra["lagrangian_bound"] <= bound + 1e-9  # SCIP can only raise it
    # the bound is below every plan: the incumbents of local search and 200 random plans
    comfort_best = local_search(problem, np.argmin(problem.cost, axis=1))
    assert objective <= problem.objective(comfort_best) + 1e-9  # the best incumbent is kept
    allowed = [np.flatnonzero(np.isfinite(row)) for row in problem.cost]
    for _ in range(200):
        plan = np.array([rng.choice(a) for a in allowed])
        assert bound <= problem.objective(plan)


def test_greedy_controller_turns_on_the_hottest_units_while_each_brings_it_closer():
    fleet = make_fleet(4, seed=1)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    ctx = _context(model, fleet.temp_initial_c, [30.0], [500.0], [11.0])
    assert ctx.freedom.free.all()
    # temperatures 22.85, 22.94, 23.26, 22.93 °C: unit 2 (5.67 kW) then unit 1 (5.04 kW) go
    # on; unit 3 (4.89 kW) would overshoot 11 kW by more than it closes
    assert np.argsort(-fleet.temp_initial_c).tolist() == [2, 1, 3, 0]
    ctrl = GreedyController()
    ctrl.reset(model)
    d = ctrl.decide(ctx)
    assert d.hvac_on.tolist() == [False, True, True, False]
    p = fleet.hvac_power_kw
    assert d.stats.objective == pytest.approx((p[1] + p[2] - 11.0) ** 2, rel=1e-12)
    assert d.stats.status == SolveStatus.HEURISTIC
    assert np.isnan(d.stats.best_bound) and np.isnan(d.stats.gap)  # no optimality claim
