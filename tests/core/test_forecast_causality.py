"""The controller never sees the future (docs/forecasts.md), and its decisions reproduce.

Perturbing the profile's actuals from step m on (step m's own values are still future when
its decision is taken) and the uploaded forecasts issued after t_m must leave every
decision of steps <= m bit-identical, for every realistic forecaster and both controllers.
The same check fails for ``perfect``, the paper's oracle, which sees step m's PV at t_m.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from dpflex.core.closed_loop import ClosedLoopResult, simulate_closed_loop
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.forecast import (
    REALISTIC_FORECASTERS,
    SiteLocation,
    UploadedForecast,
    build_forecaster,
)
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.scenarios.measured import measured_profile

HISTORY_DAYS = 2
M = 22  # the perturbed step: 11:00 of the run's day (30-min steps)
HORIZON = 4


@lru_cache(maxsize=1)
def _inputs() -> tuple[Profile, Profile, np.ndarray]:
    """History (2 days) and run (1 day) of measured July data at 30-min steps; the noise
    draws (seeded, data-independent)."""
    mp = measured_profile(days=HISTORY_DAYS + 1, t_step_min=30, n_buildings=12, start="07-09")
    p, spd = mp.profile, 48
    cut = HISTORY_DAYS * spd

    def part(sl: slice) -> Profile:
        return Profile(p.timestamp[sl], p.pv_kw[sl], p.temp_outdoor_c[sl], p.ghi_w_m2[sl],
                       p.t_step_h)

    history, run = part(slice(0, cut)), part(slice(cut, None))
    noise = -release_reference_kw(PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7),
                                  np.zeros(run.steps)).reference_kw
    return history, run, np.asarray(noise)


def _perturbed(run: Profile, m: int) -> Profile:
    pv, temp, ghi = run.pv_kw.copy(), run.temp_outdoor_c.copy(), run.ghi_w_m2.copy()
    pv[m:] = pv[m:] * 0.3 + 5.0
    temp[m:] += 4.0
    ghi[m:] *= 0.4
    return dataclasses.replace(run, pv_kw=pv, temp_outdoor_c=temp, ghi_w_m2=ghi)


def _uploaded(run: Profile, *, perturb_after_s: float | None = None) -> UploadedForecast:
    """Forecasts issued at every step start for the next HORIZON steps: the day-old PV
    scaled by 1.1 (vendor-like, not the actuals). Optionally, every row issued after
    ``perturb_after_s`` is changed."""
    t = np.array([x.timestamp() for x in run.timestamp])
    issued, target, pv = [], [], []
    for k in range(run.steps):
        for h in range(HORIZON):
            if k + h < run.steps:
                issued.append(t[k])
                target.append(t[k + h])
                pv.append(1.1 * run.pv_kw[(k + h) % run.steps] + 0.5 * h)
    issued_a, pv_a = np.array(issued), np.array(pv)
    if perturb_after_s is not None:
        pv_a[issued_a > perturb_after_s] *= 3.0
    nan = np.full(len(issued), np.nan)
    return UploadedForecast(issued_a, np.array(target), pv_a, nan, nan.copy())


def _run(forecast: str, controller: str, run: Profile, uploaded: UploadedForecast | None,
         location: SiteLocation | None = None) -> ClosedLoopResult:
    history, _, noise = _inputs()
    fleet = generate_fleet(12, seed=3)
    spec = ControlSpec(controller=controller, horizon_steps=HORIZON, forecast=forecast)
    actual = [np.concatenate([getattr(history, c), getattr(run, c)])
              for c in ("pv_kw", "temp_outdoor_c", "ghi_w_m2")]
    forecaster = build_forecaster(forecast, actual_pv_kw=actual[0],
                                  actual_temp_outdoor_c=actual[1], actual_ghi_w_m2=actual[2],
                                  horizon_steps=HORIZON, uploaded=uploaded,
                                  location=location)
    return simulate_closed_loop(fleet, run, run.pv_kw - noise, spec.build(),
                                forecaster=forecaster, noise_kw=noise, history=history)


def _pair(forecast: str, controller: str, location: SiteLocation | None = None
          ) -> tuple[ClosedLoopResult, ClosedLoopResult]:
    _, run, _ = _inputs()
    t_m = run.timestamp[M].timestamp()
    changed = _perturbed(run, M)
    return (_run(forecast, controller, run, _uploaded(run), location),
            _run(forecast, controller, changed, _uploaded(run, perturb_after_s=t_m), location))


def _identical_through_m(a: ClosedLoopResult, b: ClosedLoopResult) -> bool:
    return bool(np.array_equal(a.hvac_on[: M + 1], b.hvac_on[: M + 1]))


@pytest.mark.parametrize("controller", ["greedy", "miqp"])
@pytest.mark.parametrize("forecast", REALISTIC_FORECASTERS)
def test_decisions_through_step_m_ignore_everything_after_t_m(forecast, controller):
    a, b = _pair(forecast, controller)
    assert _identical_through_m(a, b)
    # so are the forecasts the controller was told, and the margins it planned with
    for name in ("pv_kw", "temp_outdoor_c", "ghi_w_m2", "margin_c"):
        np.testing.assert_array_equal(getattr(a.forecasts, name)[: M + 1],
                                      getattr(b.forecasts, name)[: M + 1])
    # the perturbation is not vacuous: later decisions (or the plant) do change
    assert not np.array_equal(a.hvac_on, b.hvac_on) or not np.array_equal(
        a.temp_indoor_c, b.temp_indoor_c)


def test_auto_at_the_pv_location_ignores_everything_after_t_m_too():
    # with the location the night rule is on (night steps from public geometry only) and
    # checks its premise on the measured past: the perturbation (PV > 0 at night from
    # step m on) switches it off, but only after t_m
    a, b = _pair("auto", "greedy", SiteLocation(39.742, -105.18))
    assert _identical_through_m(a, b)
    for name in ("pv_kw", "temp_outdoor_c", "ghi_w_m2", "margin_c"):
        np.testing.assert_array_equal(getattr(a.forecasts, name)[: M + 1],
                                      getattr(b.forecasts, name)[: M + 1])
    assert not np.array_equal(a.forecasts.pv_kw, b.forecasts.pv_kw)


@pytest.mark.parametrize("controller", ["greedy", "miqp"])
def test_the_same_check_fails_for_the_perfect_oracle(controller):
    a, b = _pair("perfect", controller)
    assert not _identical_through_m(a, b)


@pytest.mark.parametrize("forecast", ["perfect", "ml", "uploaded", "auto"])
def test_a_seeded_run_repeats_its_decisions_bit_for_bit(forecast):
    # work limits end each step (SCIP nodes, LP iterations, the heuristics' budget; the
    # ML fits on one thread), so two runs of the same inputs decide the same
    _, run, _ = _inputs()
    a = _run(forecast, "miqp", run, _uploaded(run))
    b = _run(forecast, "miqp", run, _uploaded(run))
    np.testing.assert_array_equal(a.hvac_on, b.hvac_on)
    assert [s.objective for s in a.step_stats] == [s.objective for s in b.step_stats]
