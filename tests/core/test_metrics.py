"""Run metrics whose parts add up: the comfort card's causes and the solver's record."""

from __future__ import annotations

import numpy as np
import pytest

from dpflex.core.closed_loop import ClosedLoopResult, ForecastRecord
from dpflex.core.control import SolveStatus, StepStats
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.metrics import run_metrics
from dpflex.core.thermal import DiscreteThermalModel
from service_support import small_profile


def _random_loop(seed: int, n: int = 8) -> tuple:
    """A fleet driven by random ON/OFF decisions for a day: every kind of violation."""
    fleet = generate_fleet(n, seed=3)
    profile = small_profile(n, days=1, t_step_min=60)
    model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    rng = np.random.default_rng(seed)
    k = profile.pv_kw.size
    on = (rng.random((k, n)) < 0.5).astype(np.int8)
    temps = np.empty((k + 1, n))
    temps[0] = fleet.temp_initial_c
    for t in range(k):
        temps[t + 1] = model.step_c(temps[t], on[t], drive[t])
    power = (on * fleet.hvac_power_kw).sum(axis=1).astype(np.float64)
    stats = tuple(
        StepStats(SolveStatus.OPTIMAL if t % 3 else SolveStatus.TIME_LIMIT, 0.01,
                  objective=10.0 + t, best_bound=10.0 + t - (t % 4), gap=0.0,
                  extra={"scip_ran": float(t % 2 == 0), "scip_improved": float(t % 4 == 0),
                         "scip_certified": float(t % 6 == 0)})
        for t in range(k))
    result = ClosedLoopResult(
        hvac_on=on, temp_indoor_c=temps, reference_kw=profile.pv_kw, fleet_power_kw=power,
        envelope_min_kw=np.zeros(k), envelope_max_kw=np.full(k, power.max()),
        step_stats=stats, wall_s=1.0, controller="test", horizon_steps=1,
        forecasts=ForecastRecord(  # perfect knowledge: the temperatures it expected
            forecaster="perfect", oracle=True, settings={}, pv_kw=profile.pv_kw[:, None],
            temp_outdoor_c=profile.temp_outdoor_c[:, None], ghi_w_m2=profile.ghi_w_m2[:, None],
            persistence_pv_kw=np.full(k, np.nan), margin_c=np.zeros((k, n)),
            temp_predicted_c=temps[1:]))
    return fleet, profile, result


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_the_comfort_parts_sum_to_the_violation_caused_by_control(seed: int) -> None:
    fleet, profile, result = _random_loop(seed)
    m = run_metrics(fleet, profile, result)
    total = m.control_caused_violation_degh
    assert total > 0 and m.below_band_after_on_degh > 0 and m.above_band_after_off_degh > 0
    assert m.above_band_after_off_degh + m.below_band_after_on_degh == pytest.approx(
        total, rel=1e-12)
    assert m.avoidable_violation_degh + m.control_caused_not_avoidable_degh == pytest.approx(
        total, rel=1e-12)
    # everything outside the band is the part caused by control plus the parts that are not
    temps_end = result.temp_indoor_c[1:]
    outside = (np.maximum(temps_end - fleet.temp_max_c, 0)
               + np.maximum(fleet.temp_min_c - temps_end, 0)).sum() * profile.t_step_h
    assert total + m.above_band_after_on_degh + m.below_band_drift_off_degh == pytest.approx(
        outside, rel=1e-12)
    assert m.above_band_degh == pytest.approx(
        m.above_band_after_off_degh + m.above_band_after_on_degh, rel=1e-12)


def test_the_solver_record_counts_what_scip_did_and_the_absolute_gap() -> None:
    fleet, profile, result = _random_loop(1)
    m = run_metrics(fleet, profile, result)
    k = result.steps
    assert m.steps_scip_ran == len(range(0, k, 2))
    assert m.steps_scip_improved == len(range(0, k, 4))
    assert m.steps_scip_certified == len(range(0, k, 6))
    gaps = np.array([t % 4 for t in range(k)], dtype=float)
    assert m.gap_abs_median == pytest.approx(np.median(gaps))
    assert m.gap_abs_p95 == pytest.approx(np.percentile(gaps, 95))
