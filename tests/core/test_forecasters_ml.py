"""The machine-learned forecaster (docs/forecasts.md): its features against values computed
by hand, causality of its training data, validation, refits and bounds."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.core.forecast import PastData, StepCalendar
from dpflex.core.forecast.clearsky import (
    ClearSkyCurves,
    ClearSkyPersistenceForecaster,
    SiteLocation,
    clearsky_forecast,
    pvlib_clearsky_ghi,
)
from dpflex.core.forecast.ml import MlForecaster, feature_matrix
from forecast_support import calendar


def test_ml_features_of_an_origin_use_only_the_steps_before_it():
    spd, w = 4, 2
    values = np.arange(12, dtype=float)  # steps 0..11
    clearsky = np.full(12, 10.0)
    slot = np.arange(12) % spd
    x, base = feature_matrix(values, clearsky, slot, spd, w, np.array([8]), np.array([1]),
                             scale=10.0)
    # origin 8 (knows 0..7), lead 1 -> target 9; k = (6 + 7) / 20 = 0.65
    assert_allclose(x[0, :6], [1, 1.0, 0.65, 0.7, 0.6, (9 - 4) / 10])
    assert_allclose(base, [0.7 * 10.0])  # last step's index 7 / 10 times the clear sky 10
    changed = values.copy()
    changed[8:] = 99.0
    x2, base2 = feature_matrix(changed, clearsky, slot, spd, w, np.array([8]), np.array([1]),
                               scale=10.0)
    assert_allclose(x2, x)
    assert_allclose(base2, base)


# (cs past, PV past, cs ahead) of the 8-step blocks [8i, 8i + 8) of a 72-step series
# (4 steps a day, a 2-step window), the origin at 8i + 4; the clear sky in 1/16 kW, its
# peak 10/16 = 0.625 kW, so "sunny" is a window sum > 0.1 x 0.625 x 2 = 2/16 and "lit" a
# last step > 1/16. Hand-computed k (window index, else the index of the last day, else 1)
# and k_last (the last step's index when lit, else k), both clipped to [0, 1.2]:
_FEATURE_BLOCKS = [
    # sunny, k = 0.7 / 1.0; lit, k_last = 0.3 / 0.375
    ((2, 4, 10, 6), (0.1, 0.3, 0.4, 0.3), (8, 6, 4, 2), 0.7, 0.8),
    # sunny, k = 0.75 / 0.5 = 1.5 -> 1.2; k_last = 0.35 / 0.25 = 1.4 -> 1.2
    ((4, 4, 4, 4), (0.3, 0.1, 0.4, 0.35), (10, 8, 6, 4), 1.2, 1.2),
    # sunny, k = -0.05 / 0.5 -> 0; k_last = -0.1 / 0.25 -> 0 (a sensor offset below 0)
    ((6, 6, 4, 4), (0.2, 0.1, 0.05, -0.1), (4, 3, 2, 1), 0.0, 0.0),
    # window 2/16 (not above the threshold): the day's 0.75 / (20/16) = 0.6; last step
    # 1/16 (not above): k_last = k
    ((10, 8, 1, 1), (0.4, 0.3, 0.02, 0.03), (0, 0, 2, 4), 0.6, 0.6),
    # window 1/16: the day's 0.85 / (10/16) = 1.36 -> 1.2; dark last step
    ((5, 4, 1, 0), (0.5, 0.3, 0.05, 0.0), (1, 3, 5, 7), 1.2, 1.2),
    # window 1/16: the day's -0.05 / (5/16) -> 0
    ((2, 2, 1, 0), (-0.01, -0.02, -0.01, -0.01), (2, 4, 6, 8), 0.0, 0.0),
    # a day without clear sky: 1
    ((0, 0, 0, 0), (0.0, 0.01, -0.02, 0.0), (0, 2, 4, 6), 1.0, 1.0),
    # window 3/16, sunny (not with the peak floored at 1 kW, nor above 0.1 / peak x 2):
    # 0.15 / (3/16) = 0.8, not the day's 0.2 / (5/16); last step 1.5/16 lit: 0.05 / (1.5/16)
    ((2, 0, 1.5, 1.5), (0.05, 0.0, 0.1, 0.05), (3, 5, 7, 9), 0.8, 0.05 * 16 / 1.5),
]


def test_ml_features_match_hand_computed_values_for_each_rule_of_the_clear_sky_index():
    cs, pv = np.zeros(72), np.zeros(72)
    for i, (cs_past, pv_past, cs_ahead, _, _) in enumerate(_FEATURE_BLOCKS, start=1):
        cs[8 * i: 8 * i + 8] = np.array([*cs_past, *cs_ahead]) / 16
        pv[8 * i: 8 * i + 8] = [*pv_past, 5.0, 5.0, 5.0, 5.0]  # from the origin on: unused
    origins = np.repeat(np.arange(12, 72, 8), 4)
    leads = np.tile(np.arange(4), 8)
    x, base = feature_matrix(pv, cs, np.arange(72) % 4, 4, 2, origins, leads, scale=2.0)
    assert x.shape == (32, 10) and x.dtype == np.float64 and base.dtype == np.float64
    for i, (_, pv_past, cs_ahead, k, k_last) in enumerate(_FEATURE_BLOCKS):
        rows = slice(4 * i, 4 * i + 4)
        cs_t = np.array(cs_ahead) / 16
        expected = np.column_stack([
            [0.0, 1.0, 2.0, 3.0], cs_t / 2.0, np.full(4, k),
            np.full(4, pv_past[3] / 2.0), np.full(4, pv_past[2] / 2.0),  # last two values
            np.array(pv_past) / 2.0,  # one day before each target: the origin's past day
            [0.0, 1.0, 0.0, -1.0], [1.0, 0.0, -1.0, 0.0],  # target slots 0, 1, 2, 3 of 4
            k * cs_t / 2.0, k_last * cs_t / 2.0,
        ])
        assert_allclose(x[rows], expected, rtol=1e-12, atol=1e-15, err_msg=f"block {i + 1}")
        assert_allclose(base[rows], k_last * cs_t, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("poison", [np.nan, 1e9, "cut"])
def test_ml_features_of_every_origin_ignore_the_values_from_the_origin_on(poison):
    spd, days = 8, 5
    n_steps = spd * days
    cs = np.tile([0.0, 0.0, 0.2, 0.6, 1.0, 0.7, 0.3, 0.0], days)  # known ahead
    pv = cs * (0.6 + 0.4 * np.sin(np.arange(n_steps) / 3.0)) - 0.01 * (cs == 0)
    slot = np.arange(n_steps) % spd
    for n in range(spd + 2, n_steps - 1):
        leads = np.arange(min(spd, n_steps - n))
        origins = np.full(leads.size, n)
        x, base = feature_matrix(pv, cs, slot, spd, 3, origins, leads, scale=0.9)
        if poison == "cut":
            seen = pv[:n]  # only the past, as the forecaster has it
        else:
            seen = pv.copy()
            seen[n:] = poison
        x2, base2 = feature_matrix(seen, cs, slot, spd, 3, origins, leads, scale=0.9)
        assert np.isfinite(x).all() and np.isfinite(base).all()
        assert_allclose(x2, x, rtol=0, atol=0, err_msg=f"origin {n}")
        assert_allclose(base2, base, rtol=0, atol=0, err_msg=f"origin {n}")


def _sunny_days(n: int) -> np.ndarray:
    """Hourly PV [kW] of identical clear days: 5 sin(pi (hour - 6) / 12) by day, 0 by night."""
    hour = np.arange(n) % 24
    return np.maximum(5.0 * np.sin(np.pi * (hour - 6) / 12), 0.0)


@pytest.mark.parametrize(("horizon", "window_h", "days", "rows", "validated"), [
    # origins 26 (a day + 2 steps) .. 47, leads 0..5, targets before 48: 6 x 22 - 15
    (6, 1.0, 2, 6 * 22 - (0 + 1 + 2 + 3 + 4 + 5), False),
    # leads 0..4: 5 x 22 - 10 = 100 rows, the fewest a fit is made from
    (5, 1.0, 2, 5 * 22 - 10, False),
    # a 30-step window: origins from 30 (window > a day + 2), 72 steps: 6 x 42 - 15
    (6, 30.0, 3, 6 * 42 - 15, False),
    # a horizon beyond the day: leads 0..22 only (lead < steps_per_day), origins 26 .. 71:
    # sum over h = 0..22 of 46 - h
    (30, 1.0, 3, 23 * 46 - sum(range(23)), True),
    # 3 days, leads 0..4: 5 x 46 - 10 rows, of which 5 x 22 - 10 = 100 (target < 48)
    # outside the held-out day, the fewest a validation is made from
    (5, 1.0, 3, 5 * 46 - 10, True),
])
def test_ml_trains_on_every_origin_and_lead_whose_target_is_in_the_past(horizon, window_h,
                                                                        days, rows, validated):
    cal = calendar(96, steps_per_day=24)
    f = MlForecaster(horizon_steps=horizon, min_train_days=days, window_h=window_h)
    f.start(cal)
    n = 24 * days
    pv = _sunny_days(n)
    f.forecast(PastData(pv[: n - 1], np.full(n - 1, 15.0), 200.0 * pv[: n - 1], 20.0), 6)
    assert f.trainings == []  # a step short of the days asked for: no fit yet
    f.forecast(PastData(pv, np.full(n, 15.0), 200.0 * pv, 20.0), 6)
    (record,) = f.trainings
    assert record["rows"] == rows
    assert (record["at_global_step"], record["training_steps"]) == (n, [0, n])
    # validated when at least 100 rows are left outside the last day
    assert ("validation" in record) == validated


def test_ml_validates_each_fit_on_the_last_day_of_its_training_data():
    cal = calendar(168, steps_per_day=24)
    pv = _sunny_days(144) * (1.0 + 0.1 * np.sin(np.arange(144) / 7.0))
    f = MlForecaster(horizon_steps=6, min_train_days=6)
    f.start(cal)
    f.forecast(PastData(pv, np.full(144, 15.0), 200.0 * pv, 20.0), 6)
    (record,) = f.trainings
    # pairs (origin 26..143, lead 0..5) with target < 144; held out: target >= 120
    pairs = np.array([(o, h) for o in range(26, 144) for h in range(6) if o + h < 144]).T
    target = pairs.sum(axis=0)
    held = target >= 120
    assert record["rows"] == 6 * 118 - 15 == target.size and held.sum() == 144
    validation = record["validation"]
    assert validation["held_out"] == "the last day of the training data"
    assert validation["rows"] == 144
    mae = validation["mae"]
    # persistence: the value before the origin held for the target
    o, h = pairs[:, held]
    assert mae["persistence_kw"] == pytest.approx(
        np.mean([abs(pv[oi - 1] - pv[oi + hi]) for oi, hi in zip(o, h, strict=True)]),
        rel=1e-12)
    # clear-sky persistence of the last step (the ML's base), from the past of each origin
    cs = ClearSkyCurves(cal, 14, None).at(pv, np.arange(144))
    x, base = feature_matrix(pv, cs, cal.slot, 24, 1, *pairs, scale=pv.max())
    assert mae["clearsky_persistence_kw"] == pytest.approx(
        np.mean(np.abs(base[held] - pv[target[held]])), rel=1e-12)
    # the ML: a model fitted on the other rows only (target < 120), on the held-out rows
    from sklearn.ensemble import HistGradientBoostingRegressor

    from dpflex.core.forecast.ml import _MODEL_SETTINGS

    y = (pv[target] - base) / pv.max()
    model = HistGradientBoostingRegressor(**_MODEL_SETTINGS).fit(x[~held], y[~held])
    with_ml = np.maximum(base[held] + pv.max() * model.predict(x[held]), 0.0)
    assert mae["ml_kw"] == pytest.approx(np.mean(np.abs(with_ml - pv[target[held]])),
                                         rel=1e-9)
    assert mae["ml_kw"] < mae["clearsky_persistence_kw"]  # the residual model helps here


class _FitRecorder:
    """A stand-in for ``MlForecaster._fit``: records each (x, y) it is given and returns a
    model whose residual is 0.5 x the last value's feature - 0.1 (below 0 at night)."""

    def __init__(self) -> None:
        self.fits: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, x: np.ndarray, y: np.ndarray) -> _LinearResidual:
        self.fits.append((x.copy(), y.copy()))
        return _LinearResidual()


class _LinearResidual:
    def predict(self, x: np.ndarray) -> np.ndarray:
        return 0.5 * x[:, 3] - 0.1


def test_ml_validation_record_is_each_forecasts_mae_on_the_held_out_last_day():
    cal = calendar(120, steps_per_day=24)
    pv = _sunny_days(98) * (1.0 + 0.1 * np.sin(np.arange(98) / 7.0))
    f = MlForecaster(horizon_steps=6, min_train_days=4)
    f.start(cal)
    f._fit = fits = _FitRecorder()  # type: ignore[method-assign]
    block = f.forecast(PastData(pv[:96], np.full(96, 15.0), 200.0 * pv[:96], 20.0), 6)
    # pairs (origin 26..95, lead 0..5) with target < 96; held out: target >= 72
    o, h = np.array([(o, h) for o in range(26, 96) for h in range(6) if o + h < 96]).T
    held = o + h >= 72
    scale = pv[:96].max()
    cs = ClearSkyCurves(cal, 14, None).at(pv[:96], np.arange(96))
    x, base = feature_matrix(pv[:96], cs, cal.slot, 24, 1, o, h, scale=scale)
    y = (pv[o + h] - base) / scale
    # first fitted without the last day, then on every row
    assert len(fits.fits) == 2
    for (x_fit, y_fit), rows in zip(fits.fits, (~held, np.full(o.size, True)), strict=True):
        assert_allclose(x_fit, x[rows], rtol=0, atol=0)
        assert_allclose(y_fit, y[rows], rtol=0, atol=0)
    truth = pv[o[held] + h[held]]
    with_ml = np.maximum(base[held] + scale * (0.5 * x[held, 3] - 0.1), 0.0)
    assert np.any(base[held] + scale * (0.5 * x[held, 3] - 0.1) < 0)  # the floor at 0 counts
    (record,) = f.trainings
    assert set(record) == {"at_global_step", "at_run_step", "training_steps", "rows",
                           "validation"}
    assert (record["at_global_step"], record["at_run_step"], record["training_steps"],
            record["rows"]) == (96, 96, [0, 96], o.size)
    validation = record["validation"]
    assert set(validation) == {"held_out", "rows", "mae"}
    assert validation["held_out"] == "the last day of the training data"
    assert validation["rows"] == held.sum() == 144
    assert validation["mae"] == pytest.approx({
        "ml_kw": np.mean(np.abs(with_ml - truth)),
        "clearsky_persistence_kw": np.mean(np.abs(base[held] - truth)),
        "persistence_kw": np.mean(np.abs(pv[o[held] - 1] - truth)),
    }, rel=1e-12)
    # the model of all rows forecasts, in units of the past peak, from the fit on
    for n, forecast in ((96, block), (97, None)):
        forecast = forecast or f.forecast(
            PastData(pv[:n], np.full(n, 15.0), 200.0 * pv[:n], 20.0), 6)
        cs_n = ClearSkyCurves(cal, 14, None).at(pv[:n], np.arange(n + 6))
        xn, bn = feature_matrix(pv[:n], cs_n, cal.slot, 24, 1, np.full(6, n), np.arange(6),
                                scale=scale)
        expected = np.clip(bn + scale * (0.5 * xn[:, 3] - 0.1), 0.0, 1.2 * cs_n.max())
        expected[cs_n[n:] <= 0] = 0.0
        assert_allclose(forecast.pv_kw, expected, rtol=1e-12, atol=1e-12)
    assert len(fits.fits) == 2  # no refit before the next midnight


def test_ml_window_is_window_h_in_steps_of_the_calendar():
    cal = calendar(200, steps_per_day=96)  # 15-minute steps: 1 h is 4 steps
    pv = np.maximum(np.sin(np.pi * (np.arange(192) % 96 - 24) / 48), 0.0) * (
        1.0 + 0.2 * np.sin(np.arange(192) / 3.0))
    f = MlForecaster(horizon_steps=2, min_train_days=2, window_h=1.0)
    f.start(cal)
    f._fit = fits = _FitRecorder()  # type: ignore[method-assign]
    f.forecast(PastData(pv, np.full(192, 15.0), 200.0 * pv, 20.0), 2)
    o, h = np.array([(o, h) for o in range(98, 192) for h in range(2) if o + h < 192]).T
    cs = ClearSkyCurves(cal, 14, None).at(pv, np.arange(192))
    x4, _ = feature_matrix(pv, cs, cal.slot, 96, 4, o, h, scale=pv.max())
    x1, _ = feature_matrix(pv, cs, cal.slot, 96, 1, o, h, scale=pv.max())
    assert not np.allclose(x4[:, 2], x1[:, 2])
    assert_allclose(fits.fits[-1][0], x4, rtol=0, atol=0)


def test_ml_describes_its_model_features_curve_and_fits():
    cal = calendar(120, steps_per_day=24)
    pv = _sunny_days(96)
    f = MlForecaster(min_train_days=4)
    f.start(cal)
    f._fit = _FitRecorder()  # type: ignore[method-assign]
    f.forecast(PastData(pv, np.full(96, 15.0), 200.0 * pv, 20.0), 6)
    from dpflex.core.forecast.ml import _MODEL_SETTINGS, FEATURES

    d = f.describe()
    assert (d["name"], d["oracle"]) == ("ml", False)
    assert d["model_settings"] == _MODEL_SETTINGS and d["features"] == list(FEATURES)
    assert len(FEATURES) == 10 and "4 full days" in d["training"]
    assert d["trainings"] == f.trainings and len(d["trainings"]) == 1
    # the defaults: clear-sky persistence over the last hour, the envelope of 14 days
    assert d["clear_sky_curve"] == ClearSkyPersistenceForecaster().describe()["clear_sky_curve"]
    assert d["clear_sky_curve"].startswith("envelope of the past 14 days")
    assert d["weather"] == "as clearsky-persistence"
    site = MlForecaster(location=SiteLocation(39.742, -105.18)).describe()
    assert site["clear_sky_curve"] == "pvlib clear-sky GHI (Haurwitz) at 39.742, -105.180"


def test_ml_weather_and_its_forecast_before_a_fit_are_clear_sky_persistence_with_its_settings():
    cal = calendar(120, steps_per_day=24)
    pv = _sunny_days(72) * np.repeat([1.0, 0.6, 0.9], 24) * (
        1.0 + 0.1 * np.sin(np.arange(72) / 2.0))  # days unlike each other, some clouds
    # at 16:00 of the third day (the sun up, the windows of 1 h and 3 h differ)
    past = PastData(pv[:64], 15.0 + np.sin(np.arange(64)), 200.0 * pv[:64], 20.0)
    f = MlForecaster(window_h=3.0, envelope_days=1, min_train_days=4)
    f.start(cal)
    ref, default = (ClearSkyPersistenceForecaster(window_h=3.0, envelope_days=1),
                    ClearSkyPersistenceForecaster())
    ref.start(cal)
    default.start(cal)
    block, expected = f.forecast(past, 6), ref.forecast(past, 6)
    for got, want in ((block.pv_kw, expected.pv_kw), (block.ghi_w_m2, expected.ghi_w_m2),
                      (block.temp_outdoor_c, expected.temp_outdoor_c)):
        assert_allclose(got, want, rtol=0, atol=0)
    assert not np.allclose(block.pv_kw, default.forecast(past, 6).pv_kw)
    assert "2 full days" in MlForecaster().describe()["training"]  # the product's default


def test_ml_with_a_location_forecasts_from_pvlibs_curve():
    site = SiteLocation(39.742, -105.18)
    cal = calendar(60, steps_per_day=24)
    cs_site = pvlib_clearsky_ghi(cal.t_s, 1.0, site)
    pv = 5.0 * cs_site[:48] / cs_site.max() * (1.0 + 0.1 * np.sin(np.arange(48) / 7.0))
    f = MlForecaster(min_train_days=2, location=site)
    f.start(cal)
    f._fit = _FitRecorder()  # type: ignore[method-assign]
    block = f.forecast(PastData(pv, np.full(48, 15.0), 200.0 * pv, 20.0), 6)
    assert len(f.trainings) == 1
    cs = ClearSkyCurves(cal, 14, site).at(pv, np.arange(54))
    assert not np.allclose(cs, ClearSkyCurves(cal, 14, None).at(pv, np.arange(54)))
    x, base = feature_matrix(pv, cs, cal.slot, 24, 1, np.full(6, 48), np.arange(6),
                             scale=pv.max())
    expected = np.clip(base + pv.max() * (0.5 * x[:, 3] - 0.1), 0.0, 1.2 * cs.max())
    expected[cs[48:] <= 0] = 0.0
    assert_allclose(block.pv_kw, expected, rtol=1e-12, atol=1e-12)
    # its weather, and the clear-sky forecaster's PV and GHI, from the located curves too
    ref = ClearSkyPersistenceForecaster(location=site)
    ref.start(cal)
    located = ref.forecast(PastData(pv, np.full(48, 15.0), 200.0 * pv, 20.0), 6)
    assert_allclose(located.pv_kw, clearsky_forecast(ClearSkyCurves(cal, 14, site), pv, 6, 1),
                    rtol=1e-12)
    assert_allclose(located.ghi_w_m2, block.ghi_w_m2, rtol=0, atol=0)
    assert_allclose(block.ghi_w_m2, clearsky_forecast(ClearSkyCurves(cal, 14, site), 200.0 * pv,
                                                      6, 1), rtol=1e-12)
    assert not np.allclose(block.ghi_w_m2, clearsky_forecast(ClearSkyCurves(cal, 14, None),
                                                             200.0 * pv, 6, 1))


def _cloudy_ml_setup(n_steps: int) -> tuple[
        StepCalendar, np.ndarray, Callable[[int], PastData], MlForecaster,
        ClearSkyPersistenceForecaster]:
    """Hourly sunny days with some clouds over ``n_steps`` steps: the calendar, the PV
    [kW], the past of its first n steps, an ML forecaster (fit after 3 days, 6 steps
    ahead) and clear-sky persistence, both started."""
    cal = calendar(n_steps, steps_per_day=24)
    pv = _sunny_days(n_steps) * (1.0 + 0.1 * np.sin(np.arange(n_steps) / 7.0))  # some clouds

    def past(n: int) -> PastData:
        return PastData(pv[:n], np.full(n, 15.0), 200.0 * pv[:n], 20.0)

    f = MlForecaster(horizon_steps=6, min_train_days=3)
    f.start(cal)
    ref = ClearSkyPersistenceForecaster()
    ref.start(cal)
    return cal, pv, past, f, ref


def test_ml_refits_at_each_local_midnight_and_uses_the_model_for_leads_within_a_day():
    cal, pv, past, f, ref = _cloudy_ml_setup(121)
    for n in range(72, 121):
        f.forecast(past(n), 6)
        if n == 96:
            f.forecast(past(96), 6)  # the same midnight again: no second fit
    assert [r["at_global_step"] for r in f.trainings] == [72, 96, 120]
    # one lead: the model's first lead; a day or more ahead: clear-sky persistence
    assert_allclose(f.forecast(past(106), 1).pv_kw, f.forecast(past(106), 6).pv_kw[:1],
                    rtol=0, atol=0)
    assert not np.allclose(f.forecast(past(106), 1).pv_kw, ref.forecast(past(106), 1).pv_kw)
    assert_allclose(f.forecast(past(97), 24).pv_kw, ref.forecast(past(97), 24).pv_kw,
                    rtol=0, atol=0)
    # at the calendar's end (nothing ahead) an empty forecast, no fit
    assert f.forecast(past(121), 6).pv_kw.shape == (0,) and len(f.trainings) == 3


def test_ml_scales_features_and_residual_by_the_past_peak_even_below_1_kw():
    cal = calendar(96, steps_per_day=24, n_history=30)  # the run starts at step 30
    pv = 0.1 * _sunny_days(48)  # a 0.5 kW peak
    f = MlForecaster(horizon_steps=6, min_train_days=2)
    f.start(cal)
    f.forecast(PastData(pv, np.full(48, 15.0), 200.0 * pv, 20.0), 6)
    assert len(f.trainings) == 1 and f._scale == pytest.approx(0.5, rel=1e-12)
    assert (f.trainings[0]["at_global_step"], f.trainings[0]["at_run_step"]) == (48, 18)


def test_ml_forecast_is_clear_sky_persistence_plus_the_learned_residual():
    cal, pv, past, f, ref = _cloudy_ml_setup(120)
    # until the first fit (3 days), exactly clear-sky persistence
    before, weather = f.forecast(past(71), 6), ref.forecast(past(71), 6)
    assert_allclose(before.pv_kw, weather.pv_kw, rtol=0, atol=0)
    assert f.trainings == []
    for n in (72, 82, 90):  # midnight (the fit), 10:00, 18:00
        block, weather = f.forecast(past(n), 6), ref.forecast(past(n), 6)
        # the weather as clear-sky persistence
        assert_allclose(block.temp_outdoor_c, weather.temp_outdoor_c, rtol=0, atol=0)
        assert_allclose(block.ghi_w_m2, weather.ghi_w_m2, rtol=0, atol=0)
        # PV: the last step's clear-sky persistence plus the model's residual, x the past
        # peak; within [0, 1.2 x the clear-sky peak] and 0 where the clear sky is 0
        cs = ClearSkyCurves(cal, 14, None).at(pv[:n], np.arange(n + 6))
        x, base = feature_matrix(pv[:n], cs, cal.slot, 24, 1, np.full(6, n), np.arange(6),
                                 scale=pv[:72].max())
        assert f._scale == pv[:72].max()  # the peak of the data of the fit
        expected = np.clip(base + pv[:72].max() * f._model.predict(x), 0.0, 1.2 * cs.max())
        expected[cs[n:] <= 0] = 0.0
        assert_allclose(block.pv_kw, expected, rtol=1e-12, atol=1e-12)
        assert np.all(block.pv_kw >= 0) and np.all(block.pv_kw <= 1.2 * cs.max())
        assert not np.allclose(block.pv_kw, weather.pv_kw)  # the model is used
    assert len(f.trainings) == 1  # refitted only at the next midnight
    assert_allclose(f.forecast(past(72), 6).pv_kw[:5], 0.0, atol=0)  # night: exactly 0


class _ResidualOf:
    """A stand-in model whose residual is ``value`` for every row."""

    def __init__(self, value: float) -> None:
        self.value = value

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.full(x.shape[0], self.value)


@pytest.mark.parametrize("peak_kw", [5.0, 0.5])
def test_ml_forecast_stays_within_zero_and_the_clear_sky_bound_whatever_the_model_says(peak_kw):
    cal = calendar(120, steps_per_day=24)
    pv = _sunny_days(120) * (peak_kw / 5.0)
    f = MlForecaster(horizon_steps=6, min_train_days=3)
    f.start(cal)
    f.forecast(PastData(pv[:72], np.full(72, 15.0), 200.0 * pv[:72], 20.0), 6)  # the fit
    cs = ClearSkyCurves(cal, 14, None).at(pv[:76], np.arange(82))
    assert cs[76] == 0.0 and cs[77:82].min() > 0  # 04:00 dark, 05:00 .. 09:00 lit (smoothed)
    for residual, expected in ((10.0, 1.2 * cs.max()), (-10.0, 0.0)):
        f._model = _ResidualOf(residual)  # 10 x the past peak above / below the clear sky
        block = f.forecast(PastData(pv[:76], np.full(76, 15.0), 200.0 * pv[:76], 20.0), 6)
        # 0 where the clear sky is 0, else clipped to [0, 1.2 x the clear-sky peak]
        assert_allclose(block.pv_kw, np.where(cs[76:82] > 0, expected, 0.0), rtol=1e-12)
