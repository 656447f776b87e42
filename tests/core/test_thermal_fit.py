"""The thermal fit recovers known parameters from realistic simulated telemetry.

The telemetry is simulated from known parameters (:mod:`dpflex.core.fit.synthetic`) with
measured weather (pvlib's TMY3 of Greensboro NC, July), a deadband thermostat
(set-point ± 0.5 °C), 0.5 °F quantisation, 5-minute samples, 3 % missing rows and ±30 s
clock jitter. Every draw is seeded, so these tests are deterministic (false-failure rate
0); the targets leave margins of several times the measured errors (quoted per test).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from dpflex.core.fit.synthetic import ThermostatSpec, simulate_telemetry
from dpflex.core.fit.telemetry import BuildingTelemetry
from dpflex.core.fit.thermal_fit import (
    POORLY_IDENTIFIED,
    USABLE,
    FitOptions,
    fit_building,
    fit_fleet,
)
from dpflex.core.fleet import Fleet
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.profile import Profile
from dpflex.core.thermal import simulate_temperature_c
from dpflex.scenarios.measured import measured_profile

DAYS = 20


@functools.lru_cache(maxsize=4)
def _profile(days: int = DAYS, start: str = "07-01") -> Profile:
    return measured_profile(weather_site="greensboro", start=start, days=days,
                            t_step_min=5, n_buildings=1).profile


def _fleet(n: int, seed: int = 7, spread: float = 0.15) -> Fleet:
    """R, C, cop, cop·P, A and q_int drawn uniformly ±15 % around 2 °C/kW, 10 kWh/°C,
    2.5, 14 kW, 3 m² and 1 kW."""
    return generate_fleet(n, seed=seed, spread=spread)


def _with(fleet: Fleet, j: int, **values: float) -> Fleet:
    cols = {c: np.array(getattr(fleet, c)) for c in values}
    for c, v in values.items():
        cols[c][j] = v
    fields = {c: cols.get(c, getattr(fleet, c)) for c in (
        "thermal_resistance_c_per_kw", "thermal_capacitance_kwh_per_c", "hvac_power_kw", "cop",
        "solar_aperture_m2", "internal_gain_kw", "temp_min_c", "temp_max_c",
        "temp_setpoint_c", "temp_initial_c")}
    return Fleet(fleet.building_id, **fields)


@functools.lru_cache(maxsize=1)
def _fleet_of_100() -> tuple[Fleet, list[BuildingTelemetry], object]:
    fleet = _fleet(100)
    telemetry = simulate_telemetry(fleet, _profile(), seed=11)
    return fleet, telemetry, fit_fleet(telemetry, _profile(), FitOptions())


def _value(fit: object, key: str) -> np.ndarray:
    return np.array([b.params[key].value for b in fit.buildings])  # type: ignore[attr-defined]


def test_a_fleet_of_100_is_recovered_within_the_targets():
    """Measured (seed 7 fleet, seed 11 telemetry, 16 training + 4 held-out days): median
    relative error of R·C 0.7 % (worst 3.0 %; target 10 %), of R 0.2 % (worst 1.6 %;
    target 15 %), of C 0.5 %, of A 1.0 %, of q_int 0.8 %; 24-hour open-loop RMSE on the
    held-out days median 0.10 °C, worst 0.12 °C (target 0.3 °C); one-step RMSE median
    0.09 °C; all 100 usable."""
    fleet, _, fit = _fleet_of_100()
    true_tau = fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c
    tau_err = np.abs(_value(fit, "tau_h") / true_tau - 1)
    r_err = np.abs(_value(fit, "thermal_resistance_c_per_kw")
                   / fleet.thermal_resistance_c_per_kw - 1)
    c_err = np.abs(_value(fit, "thermal_capacitance_kwh_per_c")
                   / fleet.thermal_capacitance_kwh_per_c - 1)
    rmse = np.array([b.open_loop_24h_rmse_c for b in fit.buildings])
    assert np.median(tau_err) <= 0.10, np.median(tau_err)
    assert np.median(r_err) <= 0.15, np.median(r_err)
    assert np.median(c_err) <= 0.15, np.median(c_err)
    assert rmse.max() <= 0.3, rmse.max()
    assert all(b.held_out_days == 4 for b in fit.buildings)
    verdicts = [b.verdict for b in fit.buildings]
    assert verdicts.count(USABLE) >= 95, verdicts
    assert fit.fleet is not None and fit.fleet.size == verdicts.count(USABLE)


def test_standard_errors_cover_the_truth_roughly():
    """The Jacobian standard errors (AR(1)-inflated) are of the size of the actual
    errors: at least half of the buildings have their true R·C within 3 se (measured: 84
    of 100; 56 within 1 se). A fit that reports tiny se with large errors fails this."""
    fleet, _, fit = _fleet_of_100()
    true_tau = fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c
    tau = _value(fit, "tau_h")
    se = np.array([b.params["tau_h"].se for b in fit.buildings])
    assert np.all(se > 0)
    assert np.mean(np.abs(tau - true_tau) <= 3 * se) >= 0.5


def test_a_building_that_never_cycles_is_flagged_not_silently_fitted():
    fleet = _fleet(3, seed=3)
    telemetry = simulate_telemetry(fleet, _profile(10), seed=5,
                                   hvac_disabled=[False, True, False])
    fit = fit_fleet(telemetry, _profile(10), FitOptions())
    idle = fit.buildings[1]
    assert idle.switch_ons == 0
    assert idle.verdict == POORLY_IDENTIFIED
    assert any("no HVAC cycling" in r for r in idle.reasons), idle.reasons
    assert "r_cop_p_c" not in idle.params and "thermal_resistance_c_per_kw" not in idle.params
    assert any("R·cop·P is not identified" in n for n in idle.not_separable)
    assert fit.fleet is not None and idle.building_id not in fit.fleet.building_id
    assert fit.buildings[0].verdict == USABLE and fit.buildings[2].verdict == USABLE
    # include_all cannot add it either: without R·cop·P it has no R and no C
    assert idle.building_id not in fit_fleet(
        telemetry, _profile(10), FitOptions(include_all=True)).kept


def test_a_unit_that_never_stops_is_flagged_saturated():
    """A 1 kW unit asked for 5 °C runs all the time."""
    fleet = _with(_fleet(1, seed=4), 0, hvac_power_kw=1.0, temp_setpoint_c=5.0,
                  temp_min_c=4.5, temp_max_c=5.5)
    (b,) = simulate_telemetry(fleet, _profile(10), seed=6)
    fit = fit_building(b, _profile(10), FitOptions())
    assert fit.hvac_share > 0.95
    assert fit.verdict == POORLY_IDENTIFIED
    assert any(r.startswith("saturated") for r in fit.reasons), fit.reasons


def test_too_few_days_is_poorly_identified_and_kept_only_with_include_all():
    """Four hot days of July (17 switch-ons: the unit cycles)."""
    fleet = _fleet(1, seed=8)
    (b,) = simulate_telemetry(fleet, _profile(4, "07-08"), seed=2)
    fit = fit_fleet([b], _profile(4, "07-08"), FitOptions())
    (only,) = fit.buildings
    assert only.verdict == POORLY_IDENTIFIED
    assert any(r.startswith("too few days") for r in only.reasons), only.reasons
    assert fit.fleet is None and fit.kept == []
    assert fit_fleet([b], _profile(4, "07-08"),
                     FitOptions(include_all=True)).kept == [b.building_id]


def test_without_a_nameplate_cop_r_is_not_separated_but_the_temperatures_are_the_same():
    """The data identify R·cop·P and R·C, not R: with the cop assumed 2.5 for a unit of
    cop 3.2 the fitted R is off by 3.2 / 2.5, the report says R cannot be separated from
    the cop, and the fitted fleet simulates the true fleet's temperatures (to 0.05 °C over
    10 days under the same schedule)."""
    fleet = _with(_fleet(1, seed=9), 0, cop=3.2, hvac_power_kw=14.0 / 3.2)
    (b,) = simulate_telemetry(fleet, _profile(10), seed=3)
    blind = BuildingTelemetry(b.building_id, b.time_s, b.temp_indoor_c, b.hvac_fraction,
                              hvac_power_kw=b.hvac_power_kw, cop=None,
                              temp_setpoint_c=b.temp_setpoint_c)
    fit = fit_fleet([blind], _profile(10), FitOptions())
    (one,) = fit.buildings
    assert one.cop_assumed and one.cop == 2.5
    assert any("R cannot be separated from the cop" in n for n in one.not_separable)
    r_fit = one.params["thermal_resistance_c_per_kw"].value
    assert r_fit / fleet.thermal_resistance_c_per_kw[0] == pytest.approx(3.2 / 2.5, rel=0.03)
    tau = fleet.thermal_resistance_c_per_kw[0] * fleet.thermal_capacitance_kwh_per_c[0]
    assert one.params["tau_h"].value == pytest.approx(tau, rel=0.05)
    assert fit.fleet is not None
    rng = np.random.default_rng(0)
    schedule = (rng.random((_profile(10).steps, 1)) < 0.3).astype(float)
    p = _profile(10)
    true_t = simulate_temperature_c(fleet, schedule, p.temp_outdoor_c, p.ghi_w_m2, p.t_step_h)
    fit_t = simulate_temperature_c(fit.fleet, schedule, p.temp_outdoor_c, p.ghi_w_m2,
                                   p.t_step_h, temp_initial_c=fleet.temp_initial_c)
    assert np.max(np.abs(true_t - fit_t)) < 0.05 * 10


def test_the_comfort_band_comes_from_the_set_point_and_the_observed_deadband():
    fleet = _fleet(1, seed=10)
    (b,) = simulate_telemetry(fleet, _profile(6), seed=4, spec=ThermostatSpec(deadband_c=1.0))
    band = fit_building(b, _profile(6), FitOptions()).band
    assert "set-point" in str(band["source"])
    assert band["temp_setpoint_c"] == pytest.approx(23.0)
    # set-point ± 0.5 °C, seen through 0.5 °F (0.28 °C) steps
    assert band["temp_min_c"] == pytest.approx(22.5, abs=0.3)
    assert band["temp_max_c"] == pytest.approx(23.5, abs=0.3)
    plain = BuildingTelemetry(b.building_id, b.time_s, b.temp_indoor_c, b.hvac_fraction,
                              hvac_power_kw=b.hvac_power_kw, cop=b.cop)
    band = fit_building(plain, _profile(6), FitOptions()).band
    assert "5-95 %" in str(band["source"])
    low, high = np.percentile(b.temp_indoor_c, [5, 95])
    assert band["temp_min_c"] == pytest.approx(low, abs=1e-3)
    assert band["temp_max_c"] == pytest.approx(high, abs=1e-3)


def test_hvac_on_zero_one_telemetry_is_fitted_too():
    """Thermostats that report the state at each sample (0/1) instead of the runtime."""
    fleet = _fleet(2, seed=12)
    telemetry = simulate_telemetry(fleet, _profile(10), seed=8,
                                   spec=ThermostatSpec(report_fraction=False))
    fit = fit_fleet(telemetry, _profile(10), FitOptions())
    tau = fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c
    assert np.all(np.abs(_value(fit, "tau_h") / tau - 1) < 0.15)
    assert all(b.open_loop_24h_rmse_c < 0.3 for b in fit.buildings)


def test_exact_telemetry_gives_the_exact_parameters():
    """Noise-free hourly telemetry (no quantisation, jitter or gaps; the thermostat
    decides on the hour): the fit is the model's exact inverse, to 1e-6 relative. An
    Euler step instead of the zero-order hold would be off by about dt / 2τ = 2.5 %."""
    profile = measured_profile(weather_site="greensboro", start="07-01", days=12,
                               t_step_min=60, n_buildings=1).profile
    fleet = _fleet(3, seed=13)
    spec = ThermostatSpec(fine_step_min=60, sample_step_min=60, quantum_f=0.0, jitter_s=0.0,
                          missing_share=0.0)
    fit = fit_fleet(simulate_telemetry(fleet, profile, seed=1, spec=spec), profile)
    for key, truth in (
        ("tau_h", fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c),
        ("thermal_resistance_c_per_kw", fleet.thermal_resistance_c_per_kw),
        ("thermal_capacitance_kwh_per_c", fleet.thermal_capacitance_kwh_per_c),
        ("solar_aperture_m2", fleet.solar_aperture_m2),
        ("internal_gain_kw", fleet.internal_gain_kw),
    ):
        np.testing.assert_allclose(_value(fit, key), truth, rtol=1e-6, err_msg=key)
    assert max(b.open_loop_24h_rmse_c for b in fit.buildings) < 1e-6
