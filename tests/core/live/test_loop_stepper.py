"""The closed loop one step at a time (docs/live.md, Live stepper): the same decisions as
simulate_closed_loop, and a step replayed elsewhere leaves the same state."""

from __future__ import annotations

import numpy as np
import pytest
from stepper_support import demo_case, drive_by_hand

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.controllers import ControlSpec
from dpflex.core.deadline import DeadlineController
from dpflex.core.errors import InvalidParameterError
from dpflex.core.mpc import MiqpController


def test_a_stepper_driven_with_the_simulations_inputs_decides_what_the_simulation_decides():
    case = demo_case(start=54)
    sim = simulate_closed_loop(
        case.fleet, case.profile, case.reference_kw, case.control.build(),
        forecaster=case.forecaster(), noise_kw=case.noise_kw, history=case.history,
        robust_margin=True, compressor=case.limits)
    outcomes, temps = drive_by_hand(case, case.stepper())
    hvac_on = np.array([o.hvac_on for o in outcomes])
    assert np.array_equal(hvac_on, sim.hvac_on)
    assert np.array_equal(temps, sim.temp_indoor_c)
    assert np.array_equal(np.array([o.margin_c for o in outcomes]), sim.forecasts.margin_c)
    assert np.array_equal(np.array([o.temp_predicted_c for o in outcomes]),
                          sim.forecasts.temp_predicted_c)
    assert np.array_equal(np.array([o.locked for o in outcomes]), sim.hvac_locked)
    assert [o.stats.objective for o in outcomes] == [s.objective for s in sim.step_stats]
    pv = np.array([o.forecast.pv_kw[0] for o in outcomes])
    assert np.array_equal(pv, sim.forecasts.pv_kw[:, 0])
    # not vacuous: the margin learned, the compressor locked, the units switched
    assert sim.forecasts.margin_c.max() > 0
    assert sim.hvac_locked.sum() > 0
    assert 0 < sim.hvac_on.mean() < 1


def _ticking_deadline_controller(tick_s: float) -> DeadlineController:
    """The MIQP under a 1 s deadline on a clock that advances ``tick_s`` at every look:
    which path decides depends on the number of looks only."""
    now = [0.0]

    def clock() -> float:
        now[0] += tick_s
        return now[0]

    inner = ControlSpec().build()
    assert isinstance(inner, MiqpController)
    return DeadlineController(inner, 1.0, clock=clock)


#: the paths that decide the steps: the MIQP alone; under a deadline on a ticking clock,
#: each of the three; under a deadline of 0 s, greedy
PATHS = {None: {None}, 0.01: {"miqp", "previous_plan", "greedy"}, 0.0: {"greedy"}}


@pytest.mark.parametrize("tick_s", list(PATHS))
def test_a_fresh_stepper_that_replays_the_recorded_steps_decides_the_next_one_identically(
        tick_s):
    steps = 11
    case = demo_case(n_buildings=6, steps=steps, start=54)

    def controller() -> object:
        if tick_s is None:
            return case.control.build()
        if tick_s == 0.0:
            inner = ControlSpec().build()
            assert isinstance(inner, MiqpController)
            return DeadlineController(inner, 0.0)
        return _ticking_deadline_controller(tick_s)

    outcomes, temps = drive_by_hand(case, case.stepper(controller()))
    for m in range(1, steps):
        fresh = case.stepper(controller())
        for k in range(m):
            rec = outcomes[k]
            decided_by = None if rec.stats.deadline is None else rec.stats.deadline.decided_by
            replayed = fresh.replay(k, temps[k], case.past(k, temps[k]), rec.hvac_on,
                                    rec.plan, decided_by=decided_by)
            assert np.array_equal(replayed.reference_seen_kw, rec.reference_seen_kw)
            assert np.array_equal(replayed.hvac_on, rec.hvac_on)
            fresh.observe(k, rec.hvac_on, float(case.profile.temp_outdoor_c[k]),
                          float(case.profile.ghi_w_m2[k]))
        again = fresh.decide(m, temps[m], case.past(m, temps[m]))
        want = outcomes[m]
        assert np.array_equal(again.hvac_on, want.hvac_on), m
        assert np.array_equal(again.plan, want.plan), m
        assert again.stats.objective == want.stats.objective, m
        assert np.array_equal(again.margin_c, want.margin_c), m
        assert (again.stats.deadline is None) == (want.stats.deadline is None)
        if want.stats.deadline is not None:
            assert again.stats.deadline.decided_by == want.stats.deadline.decided_by, m
    paths = {None if o.stats.deadline is None else o.stats.deadline.decided_by
             for o in outcomes}
    assert paths == PATHS[tick_s]  # not vacuous
    if tick_s is None:  # SCIP decided every step
        assert all(o.stats.extra["scip_ran"] == 1.0 for o in outcomes[:-1])


def test_steps_are_decided_and_observed_in_order():
    case = demo_case(n_buildings=3, steps=3, forecast="persistence")
    stepper = case.stepper()
    temp = case.fleet.temp_initial_c
    with pytest.raises(InvalidParameterError, match="not the next step"):
        stepper.decide(1, temp, case.past(1, temp))
    out = stepper.decide(0, temp, case.past(0, temp))
    with pytest.raises(InvalidParameterError, match="not the next step"):
        stepper.decide(1, temp, case.past(1, temp))
    stepper.observe(0, out.hvac_on, None, None)
    with pytest.raises(InvalidParameterError, match="was not decided"):
        stepper.observe(1, out.hvac_on, None, None)
