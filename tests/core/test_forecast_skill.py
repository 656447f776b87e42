"""The skill of the forecasters on held-back measured data (docs/data.md and
docs/forecasts.md, Forecasters) and the error-by-lead scores against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.core.forecast import PastData, StepCalendar, build_forecaster, forecast_error_by_lead
from dpflex.scenarios.measured import measured_profile


def _skill(name: str, *, site: str, start: str, days: int, t_step_min: int,
           history_days: int, horizon: int = 4):
    """Forecast every step of the last ``days - history_days`` days from the past only."""
    p = measured_profile(weather_site=site, start=start, days=days, t_step_min=t_step_min,
                         n_buildings=100).profile
    spd = round(24 * 60 / t_step_min)
    n_hist = history_days * spd
    cal = StepCalendar.of(p.timestamp, p.t_step_h, n_hist)
    f = build_forecaster(name, actual_pv_kw=p.pv_kw, actual_temp_outdoor_c=p.temp_outdoor_c,
                         actual_ghi_w_m2=p.ghi_w_m2, horizon_steps=horizon)
    f.start(cal)
    k_run = p.steps - n_hist
    fc = np.full((k_run, horizon), np.nan)
    for k in range(k_run):
        g = n_hist + k
        h = min(horizon, p.steps - g)
        fc[k, :h] = f.forecast(PastData(p.pv_kw[:g].copy(), p.temp_outdoor_c[:g].copy(),
                                        p.ghi_w_m2[:g].copy(), 23.0), h).pv_kw
    by_lead = forecast_error_by_lead(fc, p.pv_kw[n_hist:], p.pv_kw[n_hist - 1:-1], p.pv_kw.max())
    mae = np.mean([e["mae_kw"] for e in by_lead])
    mae_p = np.mean([e["mae_persistence_kw"] for e in by_lead])
    return 1.0 - mae / mae_p, by_lead


@pytest.mark.parametrize("name", ["clearsky-persistence", "ml"])
def test_clearsky_and_ml_beat_persistence_on_held_back_measured_days(name):
    # NREL SERF, Golden CO: measured 15-min PV with the PSM3 weather of the same site;
    # 12 days of history, 4 held-back days forecast from the past only
    skill, by_lead = _skill(name, site="golden", start="08-01", days=16, t_step_min=15,
                            history_days=12)
    assert skill > 0.1
    assert all(e["skill"] > 0 for e in by_lead[1:])
    assert by_lead[0]["n"] == 4 * 96


def test_persistence_has_zero_skill_by_definition_and_day_persistence_is_measured():
    skill, by_lead = _skill("persistence", site="golden", start="08-01", days=4,
                            t_step_min=30, history_days=2)
    assert skill == 0.0 and all(e["skill"] == 0.0 for e in by_lead)
    skill_day, _ = _skill("day-persistence", site="golden", start="08-01", days=4,
                          t_step_min=30, history_days=2)
    assert np.isfinite(skill_day)


def test_error_by_lead_matches_hand_computed_mae_rmse_nmae_and_skill():
    # K = 4 steps, H = 2 leads; actuals and the persistence forecast of each origin
    actual = [1.0, 2.0, 4.0, 8.0]
    persistence_kw = [np.nan, 1.0, 2.0, 4.0]  # nothing measured before step 0
    forecast = [[0.0, 3.0], [2.5, 5.0], [3.0, 9.0], [8.0, 100.0]]
    by_lead = forecast_error_by_lead(forecast, actual, persistence_kw, peak_kw=10.0)
    assert [e["lead_steps"] for e in by_lead] == [0, 1]
    lead0, lead1 = by_lead
    # lead 0: origins 1..3 (origin 0 has no persistence); errors 0.5, -1, 0
    assert lead0["n"] == 3
    assert_allclose(lead0["mae_kw"], 1.5 / 3)
    assert_allclose(lead0["rmse_kw"], np.sqrt((0.25 + 1.0) / 3))
    assert_allclose(lead0["nmae"], 0.5 / 10.0)
    # persistence at lead 0: |1-2|, |2-4|, |4-8| -> 7/3
    assert_allclose(lead0["mae_persistence_kw"], 7.0 / 3)
    assert_allclose(lead0["skill"], 1.0 - 0.5 / (7.0 / 3))
    # lead 1: origins 0..2 only (origin 3's target lies after the run; its 100 is never
    # read); origin 0 has no persistence -> origins 1, 2: errors 5-4, 9-8
    assert lead1["n"] == 2
    assert_allclose(lead1["mae_kw"], 1.0)
    assert_allclose(lead1["rmse_kw"], 1.0)
    assert_allclose(lead1["mae_persistence_kw"], (abs(1.0 - 4.0) + abs(2.0 - 8.0)) / 2)
    assert_allclose(lead1["skill"], 1.0 - 1.0 / 4.5)


def test_error_by_lead_rmse_weighs_large_errors_and_skips_missing_forecasts():
    by_lead = forecast_error_by_lead([[1.0], [np.nan], [5.0]], [0.0, 0.0, 0.0],
                                     [0.0, 1.0, 1.0], peak_kw=0.5)
    (lead0,) = by_lead
    assert lead0["n"] == 2  # the nan forecast of origin 1 is not scored
    assert_allclose(lead0["mae_kw"], 3.0)
    assert_allclose(lead0["rmse_kw"], np.sqrt(13.0))
    assert_allclose(lead0["nmae"], 6.0)  # a peak below 1 kW still gives an nMAE
    assert_allclose(lead0["mae_persistence_kw"], 0.5)
    assert_allclose(lead0["skill"], 1.0 - 3.0 / 0.5)


def test_error_by_lead_is_none_where_it_is_undefined():
    # no scorable origin: everything None, n = 0
    (empty,) = forecast_error_by_lead([[1.0]], [1.0], [np.nan], peak_kw=5.0)
    assert empty == {"lead_steps": 0, "n": 0, "mae_kw": None, "rmse_kw": None, "nmae": None,
                     "mae_persistence_kw": None, "skill": None}
    # a perfect persistence (MAE 0) has no skill ratio; a profile without PV no nMAE
    (lead0,) = forecast_error_by_lead([[2.0], [3.0]], [1.0, 1.0], [1.0, 1.0], peak_kw=0.0)
    assert lead0["n"] == 2 and lead0["mae_kw"] == 1.5
    assert lead0["mae_persistence_kw"] == 0.0
    assert lead0["skill"] is None and lead0["nmae"] is None


def test_error_by_lead_has_one_entry_per_lead_even_after_an_unscorable_lead():
    # lead 0 never forecast (nan), lead 1 forecast from origin 0; lead 2 lies after the run
    forecast = [[np.nan, 3.0, 1.0], [np.nan, np.nan, np.nan]]
    by_lead = forecast_error_by_lead(forecast, [0.0, 2.0], [1.0, 1.0], peak_kw=4.0)
    assert [e["lead_steps"] for e in by_lead] == [0, 1, 2]
    assert [e["n"] for e in by_lead] == [0, 1, 0]
    assert_allclose(by_lead[1]["mae_kw"], 1.0)
    assert_allclose(by_lead[1]["skill"], 0.0)  # persistence 1 kW is also 1 kW off
