"""The soft band charges what control causes: above the band, and below it while ON.

OFF below the band is free-floating drift on a cool night (docs/model.md, Cooling-only drift).
When the MPC charged that drift at the band's 1e5 per °C, it refused cooling the reference asked
for now, so that a building would not drift below its band a step later, and lost to the
greedy on the bench's evening steps (Greensboro, 30-min steps, September).
"""

from __future__ import annotations

import numpy as np
import pytest

from brute_force import enumerate_step
from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.control import StepContext
from dpflex.core.envelope import unit_freedom
from dpflex.core.greedy import GreedyController, priority_stack_on
from dpflex.core.metrics import run_metrics
from dpflex.core.mpc import MiqpController, MiqpSettings
from dpflex.core.sequences import (
    ComfortWeights,
    comfort_cost,
    penalised_band_exit_c,
)
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet, make_profile, perfect

T_STEP_H = 0.5
COLD_C = 16.0  # outdoor air below the band: an OFF building drifts down


def _cold_step(temp_c: float, reference_kw: np.ndarray):
    fleet = make_fleet(1, temp_initial_c=temp_c)
    model = DiscreteThermalModel.for_fleet(fleet, T_STEP_H)
    horizon = reference_kw.shape[0]
    drive = model.drive_c(np.full(horizon, COLD_C), np.zeros(horizon))
    temps0 = np.array([temp_c])
    ctx = StepContext(0, temps0, drive, reference_kw, unit_freedom(model, temps0, drive[0]))
    return fleet, model, ctx


def test_the_penalty_charges_below_the_band_only_where_the_sequence_is_on():
    fleet = make_fleet(1)
    model = DiscreteThermalModel.for_fleet(fleet, T_STEP_H)
    seqs = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    # end-of-step temperatures: 0.2 below the band, then 0.3 above it, for every sequence
    temps = np.broadcast_to(np.array([22.3, 23.8]), (1, 3, 2)).copy()
    exits = penalised_band_exit_c(model, temps, seqs)
    np.testing.assert_allclose(exits[0], [[0.0, 0.3], [0.2, 0.3], [0.0, 0.3]], atol=1e-12)
    w = ComfortWeights(comfort_weight_per_c2=1.0, penalty_per_c=10.0, penalty_per_c2=100.0)
    cost = comfort_cost(model, temps, w, seqs)
    setpoint = (22.3 - 23.0) ** 2 + (23.8 - 23.0) ** 2
    above = 10.0 * 0.3 + 100.0 * 0.3**2
    below = 10.0 * 0.2 + 100.0 * 0.2**2
    np.testing.assert_allclose(
        cost[0], [setpoint + above, setpoint + above + below, setpoint + above], rtol=1e-12
    )


def test_miqp_cools_when_asked_although_the_building_then_drifts_below_its_band():
    # 23.4 °C at 16 °C outside: ON now ends at 22.56 (inside), then OFF drifts to 22.43
    # and 22.31 (below); all OFF stays inside. The reference asks for the unit now only.
    probe = make_fleet(1)
    ref = np.array([float(probe.hvac_power_kw[0]), 0.0, 0.0])
    fleet, model, ctx = _cold_step(23.4, ref)
    settings = MiqpSettings(horizon_steps=3, mip_gap=0.0)
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    decision = ctrl.decide(ctx)
    greedy_on = priority_stack_on(
        fleet.hvac_power_kw, ctx.temp_c, ctx.freedom.must_on, ctx.freedom.free, float(ref[0])
    )
    assert bool(greedy_on[0]) and bool(decision.hvac_on[0])
    truth = enumerate_step(
        fleet, ctx.temp_c, np.full(3, COLD_C), np.zeros(3), ref, settings, T_STEP_H
    )
    assert decision.stats.objective == pytest.approx(truth.optimum, rel=1e-9)
    # the plan is no worse, under the MPC's own objective, than any plan that starts with
    # the greedy's decision
    assert decision.stats.objective <= truth.best_by_first[(1,)] * (1 + 1e-12)


def test_miqp_still_refuses_cooling_that_ends_the_step_below_the_band():
    # at 22.9 °C ON ends below 22.5 while OFF stays inside: cooling would cause it
    probe = make_fleet(1)
    _, model, ctx = _cold_step(22.9, np.full(3, float(probe.hvac_power_kw[0])))
    assert ctx.freedom.must_off[0]
    ctrl = MiqpController(MiqpSettings(horizon_steps=3))
    ctrl.reset(model)
    assert not ctrl.decide(ctx).hvac_on[0]


@pytest.mark.parametrize("seed", [0, 2, 4])
def test_on_a_cool_evening_miqp_tracks_no_worse_than_greedy_and_causes_no_violation(seed):
    # six buildings near the top of the band, the outdoor air cooling from 22 to 17 °C over
    # six hours, a reference asking for 30-70 % of the fleet; the MPC sees the same (perfect)
    # future as the greedy. Of 12 such evenings (seeds 0-5, two reference levels) the MPC
    # beat the greedy on all; charging drift as a violation lost to it on these three.
    steps = 12
    fleet = make_fleet(6, seed=seed, temp_initial_c=23.4)
    profile = make_profile(np.linspace(22.0, 17.0, steps), np.zeros(steps), T_STEP_H)
    ref = np.random.default_rng(seed + 5).uniform(0.3, 0.7, steps) * float(
        fleet.hvac_power_kw.sum()
    )
    runs = {}
    for name, ctrl in (
        ("greedy", GreedyController()),
        ("miqp", MiqpController(MiqpSettings(horizon_steps=6))),
    ):
        r = simulate_closed_loop(fleet, profile, ref, ctrl, forecaster=perfect(profile))
        runs[name] = run_metrics(fleet, profile, r)
    assert runs["miqp"].control_caused_violation_degh == 0.0
    assert runs["miqp"].rmse_all_kw <= runs["greedy"].rmse_all_kw
    assert runs["miqp"].below_band_drift_off_degh > 0  # the evening does drift below
