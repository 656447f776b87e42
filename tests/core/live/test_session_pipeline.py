"""The oracle property at core level (docs/live.md, The oracle property): the session's
pieces fed the simulation's inputs (readings at step boundaries, the meter's rows, the
session's noise) decide exactly what simulate_closed_loop decides with that noise."""

from __future__ import annotations

import numpy as np
from stepper_support import demo_case

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.live.estimate import UnitStatus, classify, estimate_temperatures_c
from dpflex.core.live.noise import session_noise_kw, session_public
from dpflex.core.live.stepper import LoopStepper
from dpflex.core.privacy import PrivacySpec
from dpflex.core.thermal import DiscreteThermalModel

GOLDEN_CO = (39.742, -105.18)


def test_readings_estimates_and_session_noise_give_the_simulations_decisions():
    case = demo_case(n_buildings=12, steps=30, start=30)  # 05:00 to 10:00: night and day
    profile, fleet = case.profile, case.fleet
    spec = PrivacySpec(epsilon=0.5, sensitivity_kw=0.36, seed=21)
    public = session_public(profile.timestamp, profile.t_step_h, GOLDEN_CO)
    assert public is not None and public.any() and not public.all()
    noise = session_noise_kw(spec, public)
    sim = simulate_closed_loop(
        fleet, profile, profile.pv_kw - noise, case.control.build(),
        forecaster=case.forecaster(), noise_kw=noise, history=case.history,
        compressor=case.limits)
    # the session: odd units report at every boundary, even ones every other step only
    stepper = LoopStepper(fleet, profile.t_step_h, case.control.build(), case.forecaster(),
                          case.calendar(), compressor=case.limits, noise_kw=noise)
    model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    plant = np.empty((profile.steps + 1, fleet.size))
    plant[0] = fleet.temp_initial_c
    applied = np.zeros((profile.steps, fleet.size), dtype=np.int8)
    t_s = np.array([t.timestamp() for t in profile.timestamp])
    step_s = profile.t_step_h * 3600.0
    last_temp = plant[0].copy()
    last_at = np.full(fleet.size, t_s[0])
    for k in range(profile.steps):
        if k > 0:
            reporting = (np.arange(fleet.size) % 2 == 1) | (k % 2 == 0)
            last_temp = np.where(reporting, plant[k], last_temp)
            last_at = np.where(reporting, t_s[k], last_at)
        status = classify(last_at, t_s[k], profile.t_step_h, 2, 6)
        assert all(s == UnitStatus.FRESH for s in status)
        back = round((t_s[k] - last_at.min()) / step_s)
        temps = estimate_temperatures_c(model, last_temp, last_at, t_s[k],
                                        applied[k - back:k], drive[k - back:k])
        assert np.array_equal(temps, sim.temp_indoor_c[k])
        past = case.past(k, temps)
        out = stepper.decide(k, temps, past)
        assert np.array_equal(out.hvac_on, sim.hvac_on[k]), k
        applied[k] = out.hvac_on
        plant[k + 1] = model.step_c(plant[k], out.hvac_on, drive[k])
        stepper.observe(k, out.hvac_on, float(profile.temp_outdoor_c[k]),
                        float(profile.ghi_w_m2[k]))
    assert np.array_equal(plant, sim.temp_indoor_c)
    assert 0 < sim.hvac_on.mean() < 1
