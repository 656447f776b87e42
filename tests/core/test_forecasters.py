"""Each forecaster against values computed by hand on tiny series, and the skill of the
clear-sky and ML forecasters on held-back measured data (docs/data.md and docs/forecasts.md)."""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.core.forecast import (
    PastData,
    StepCalendar,
    UploadedForecast,
    build_forecaster,
    forecast_error_by_lead,
)
from dpflex.core.forecast.baselines import day_persistence, diurnal_persistence, persistence
from dpflex.core.forecast.clearsky import (
    ClearSkyCurves,
    ClearSkyPersistenceForecaster,
    SiteLocation,
    clearsky_envelope,
    clearsky_forecast,
    clearsky_index,
    clearsky_persistence,
    day_index,
    pvlib_clearsky_ghi,
    smooth_daily,
)
from dpflex.core.forecast.ml import MlForecaster, feature_matrix
from dpflex.core.forecast.uploaded import UploadedForecaster, latest_issued
from dpflex.scenarios.measured import measured_profile


def test_persistence_holds_the_last_measured_step():
    assert_allclose(persistence([1.0, 2.0, 3.0], 3, fallback=9.0), [3.0, 3.0, 3.0])
    assert_allclose(persistence([], 2, fallback=9.0), [9.0, 9.0])


def test_day_persistence_takes_the_same_slot_one_day_earlier():
    # 4 steps per day; past = steps 0..5; targets 6, 7, 8 -> steps 2, 3, 4
    assert_allclose(day_persistence([0, 1, 2, 3, 4, 5], 4, 3, fallback=-1), [2, 3, 4])
    # less than a day known: targets 3, 4, 5 -> no step -1 (persistence 12), steps 0, 1
    assert_allclose(day_persistence([10, 11, 12], 4, 3, fallback=-1), [12, 10, 11])


def test_diurnal_persistence_adds_yesterdays_change_to_the_last_value():
    # last 15 (step 5); a day before step 5 is step 1 (11); targets 6, 7 -> steps 2, 3
    assert_allclose(diurnal_persistence([10, 11, 12, 13, 14, 15], 4, 2, fallback=0),
                    [15 + 12 - 11, 15 + 13 - 11])
    assert_allclose(diurnal_persistence([10, 11], 4, 2, fallback=0), [11, 11])


def test_clearsky_envelope_is_the_largest_value_per_slot_over_the_last_days():
    past = [9, 9, 9, 9, 1, 5, 2, 0, 3, 4, 6, 0]  # 3 days of 4 slots; only 2 are used
    slots = [0, 1, 2, 3] * 3
    assert_allclose(clearsky_envelope(past, slots, 4, days=2, smooth_slots=1), [3, 5, 6, 0])
    # circular 3-slot moving average of [3, 5, 6, 0]
    assert_allclose(clearsky_envelope(past, slots, 4, days=2, smooth_slots=3),
                    [(0 + 3 + 5) / 3, (3 + 5 + 6) / 3, (5 + 6 + 0) / 3, (6 + 0 + 3) / 3])
    env = clearsky_envelope([1.0, 2.0], [0, 1], 4, days=2, smooth_slots=1)
    assert np.isnan(env[2]) and np.isnan(env[3])


def test_clearsky_persistence_holds_the_index_of_the_window():
    # window of 2: k = (2 + 3) / (4 + 6) = 0.5; clear sky ahead 8, 6 -> 4, 3
    assert_allclose(clearsky_persistence([0, 2, 3], [0, 4, 6], [8, 6], 2, prior=0.9), [4, 3])
    # the sun too low over the window (mean clear sky < 0.1 of the peak 10): the prior
    assert clearsky_index([0.1, 0.1], [0.5, 0.5], 2, clearsky_peak=10.0, prior=0.7) == 0.7
    # clipped to 1.2 (cloud enhancement is bounded)
    assert clearsky_index([9, 9], [5, 5], 2, clearsky_peak=5.0, prior=0.7) == 1.2


def test_day_index_is_the_last_days_index_clipped_else_1():
    cs = np.array([9.0, 0.0, 2.0, 4.0, 2.0])  # 4 slots a day; the last day: 0, 2, 4, 2
    assert day_index(np.array([0.0, 0.0, 1.0, 2.0, 1.0]), cs, 4) == 0.5  # 4 / 8, not step 0
    assert day_index(np.array([9.0, 9.0, 9.0, 9.0, 9.0]), cs, 4) == 1.2  # 36 / 8 -> 1.2
    assert day_index(np.array([0.0, 0.0, -1.0, 0.0, 0.0]), cs, 4) == 0.0  # below 0 -> 0
    assert day_index(np.array([0.0, 1.0, 1.0, 1.0]), np.array([0.0, 2.0, 2.0, 2.0]), 4) == 0.5
    assert day_index(np.array([1.0, 1.0, 1.0]), np.array([2.0, 2.0, 2.0]), 4) == 1.0  # < a day
    assert day_index(np.array([0.5, 0.5, 0.5, 0.5]), np.zeros(4), 4) == 1.0  # no sun
    assert day_index(np.array([0.1, 0.1, 0.1, 0.1]), np.full(4, 0.25), 4) == 0.4  # sum 1


def test_smooth_daily_averages_circular_neighbours_and_leaves_unseen_slots_out():
    curve = np.array([3.0, np.nan, 6.0, 0.0, 9.0])
    assert smooth_daily(curve, 1) is curve
    out = smooth_daily(curve, 3)
    # slot 0: (9 + 3) / 2 (slot 1 unseen), 2: (6 + 0) / 2, 3: (6 + 0 + 9) / 3,
    # 4: (0 + 9 + 3) / 3
    assert_allclose(out, [6.0, np.nan, 3.0, 5.0, 4.0])
    assert_allclose(smooth_daily(np.array([1.0, 2.0, 4.0, 8.0, 16.0]), 5), np.full(5, 31 / 5))
    assert np.isnan(smooth_daily(np.full(3, np.nan), 3)).all()
    # a slot seen alone keeps its value
    assert_allclose(smooth_daily(np.array([np.nan, 5.0, np.nan, np.nan]), 3),
                    [np.nan, 5.0, np.nan, np.nan])


def test_clearsky_index_is_the_window_mean_index_when_the_sun_is_up():
    # window 2 of 3 steps: (1 + 1) / (2 + 2) = 0.5; step 0 (9, 9) outside the window
    assert clearsky_index([9.0, 1.0, 1.0], [9.0, 2.0, 2.0], 2, 10.0, prior=0.7) == 0.5
    # mean clear sky 2 of a peak 10: above 0.1 x 10 = 1 (a sum 4 > 0.1 x 10 x 2 = 2) ...
    assert clearsky_index([0.4, 0.4], [1.0, 1.0], 2, 10.0, prior=0.7) == 0.7  # ... 1: not
    assert clearsky_index([0.4, 0.4], [1.1, 1.1], 2, 10.0, prior=0.7) == pytest.approx(0.8 / 2.2)
    assert clearsky_index([-1.0, 0.5], [2.0, 2.0], 2, 10.0, prior=0.7) == 0.0  # below 0
    assert clearsky_index([], [], 2, 10.0, prior=0.7) == 0.7  # nothing measured
    assert clearsky_index([1.0], [2.0], 1, 1.0, prior=0.7) == 0.5  # peak 1: threshold 0.1
    assert clearsky_index([1.0], [0.5], 1, 8.0, prior=0.7) == 0.7  # threshold 0.8


def test_clearsky_persistence_takes_the_peak_over_the_past_and_ahead():
    # past clear sky 1, 1 (peak 1 alone: sunny); ahead 30: the peak is 30, so the mean 1 is
    # below 0.1 x 30 -> the prior
    assert_allclose(clearsky_persistence([0.5, 0.5], [1.0, 1.0], [30.0], 2, 0.9), [27.0])
    assert_allclose(clearsky_persistence([0.5, 0.5], [1.0, 1.0], [5.0], 2, 0.9), [2.5])
    # a clear sky below 1 (kW of a small system): the peak 0.5 is not floored at 1
    assert_allclose(clearsky_persistence([0.04, 0.04], [0.08, 0.08], [0.5], 2, 0.9), [0.25])
    # nothing measured: the prior
    assert_allclose(clearsky_persistence([], [], [5.0], 2, 0.9), [4.5])
    # unseen (nan) slots ahead do not hide the peak
    assert_allclose(clearsky_persistence([0.5, 0.5], [1.0, np.nan], [30.0, np.nan], 1, 0.9),
                    [27.0, np.nan])


def test_clearsky_persistence_forecaster_uses_the_last_days_index_at_dawn_and_never_below_0():
    # 8 slots of 3 h; two days measured and the first slot of the third; at slot 1 the
    # 3-h window (slot 0) has no clear sky: the prior is the index of the last 8 steps
    cal = _calendar(24, steps_per_day=8)
    pv = np.array([0, 0, 0, 3, 8, 5, 0, 0, 0, 0, 0, 2, 6, 4, 0, 0, 0], dtype=float)
    temp = 15.0 + np.arange(17) % 8 + 0.1 * np.arange(17)
    f = ClearSkyPersistenceForecaster(window_h=3.0)
    f.start(cal)
    block = f.forecast(PastData(pv, temp, 100.0 * pv, 20.0), 3)
    env = ClearSkyCurves(cal, 14, None).at(pv, np.arange(20))
    k = pv[9:17].sum() / env[9:17].sum()
    assert env[16] == 0.0 and 0 < k < 1
    assert_allclose(block.pv_kw, k * env[17:20], rtol=1e-12)
    assert_allclose(block.ghi_w_m2, 100.0 * k * env[17:20], rtol=1e-12)
    # outdoor temperature: diurnal persistence, the last value plus yesterday's change
    assert_allclose(block.temp_outdoor_c, temp[16] + temp[9:12] - temp[8], rtol=1e-12)
    # before a day is known: persistence, but not below 0 (a sensor offset)
    short = f.forecast(PastData(np.array([0.0, -0.01]), temp[:2], np.array([0.0, -1.0]),
                                20.0), 2)
    assert_allclose(short.pv_kw, [0.0, 0.0], atol=0)
    assert_allclose(short.ghi_w_m2, [0.0, 0.0], atol=0)
    # nothing measured yet (a run without history): 0
    none = f.forecast(PastData(np.zeros(0), np.zeros(0), np.zeros(0), 20.0), 2)
    assert_allclose(none.pv_kw, [0.0, 0.0], atol=0)
    assert_allclose(none.ghi_w_m2, [0.0, 0.0], atol=0)
    # at the calendar's end: only the steps left, then nothing
    for n, left in ((23, 1), (24, 0)):
        full = np.r_[pv, pv[: n - 17]]
        got = f.forecast(PastData(full, np.r_[temp, temp[: n - 17]], 100.0 * full, 20.0), 3)
        assert got.pv_kw.shape == got.ghi_w_m2.shape == (left,)


def test_pvlib_clear_sky_is_zero_at_night_and_peaks_near_solar_noon():
    start = datetime(2016, 7, 10, tzinfo=UTC)
    t_s = np.array([(start + timedelta(hours=h)).timestamp() for h in range(24)])
    ghi = pvlib_clearsky_ghi(t_s, 1.0, SiteLocation(39.742, -105.18))
    assert ghi[7] == 0.0 and ghi[8] == 0.0  # 01:30 and 02:30 local (UTC-7)
    assert int(np.argmax(ghi)) in (18, 19)  # solar noon in Golden is about 19:00 UTC
    assert 900 < ghi.max() < 1100


def test_pvlib_clear_sky_is_haurwitz_at_the_step_mid_points():
    """Haurwitz (1945): GHI = 1098 cos z exp(-0.059 / cos z) [W/m²] with z the apparent
    zenith (pvlib's solar position of the site), taken at the middle of each step: a 1 h
    step from 10:00 UTC is the sky at 10:30, a 15-minute step from 10:00 the sky at
    10:07:30."""
    import pandas as pd
    from pvlib.location import Location

    site = SiteLocation(48.1, 11.6)
    start = datetime(2024, 6, 21, 10, tzinfo=UTC)
    for step_h, mid in ((1.0, timedelta(minutes=30)), (0.25, timedelta(seconds=450))):
        sun = Location(48.1, 11.6, tz="UTC").get_solarposition(pd.DatetimeIndex([start + mid]))
        zenith = sun["apparent_zenith"].iloc[0]
        cos_z = np.cos(np.radians(zenith))
        want = 1098.0 * cos_z * np.exp(-0.059 / cos_z)
        assert pvlib_clearsky_ghi([start.timestamp()], step_h, site)[0] == pytest.approx(
            want, rel=1e-9)
    # a 2 h step is the instant in its middle (a step of length 0)
    assert pvlib_clearsky_ghi([start.timestamp()], 2.0, site)[0] == pytest.approx(
        pvlib_clearsky_ghi([start.timestamp() + 3600.0], 0.0, site)[0], rel=1e-12)


def test_with_a_location_the_clear_sky_curve_is_pvlibs_scaled_to_the_measured_peak():
    # PV measured at exactly 4 kW per 1000 W/m² of clear sky: the curve ahead is the same
    # 4 kW per 1000 W/m² of pvlib's clear sky at those steps (a second day of hourly steps)
    site = SiteLocation(39.742, -105.18)
    start = datetime(2016, 7, 10, tzinfo=UTC)
    cal = StepCalendar.of([start + timedelta(hours=h) for h in range(48)], 1.0, 0)
    ghi = pvlib_clearsky_ghi(cal.t_s, 1.0, site)
    curves = ClearSkyCurves(cal, 14, site)
    past = 0.004 * ghi[:30]
    assert_allclose(curves.at(past, np.arange(30, 48)), 0.004 * ghi[30:48], rtol=1e-12)
    assert curves.at(np.zeros(30), np.arange(30, 48)) is None  # no sun measured yet
    assert_allclose(curves.at(0.0002 * ghi[:30], np.arange(30, 48)),  # a peak below 1 kW
                    0.0002 * ghi[30:48], rtol=1e-12)
    assert curves.at(np.zeros(0), np.arange(5)) is None  # nothing measured yet (first step)
    assert ClearSkyCurves(cal, 14, None).curve is None
    # the scale is the largest value of the last envelope_days days over the curve's
    # largest value in them: day 1 at 8 kW per 1000 W/m², day 2 at 4 -> 4 with 1 day kept
    cal3 = StepCalendar.of([start + timedelta(hours=h) for h in range(72)], 1.0, 0)
    ghi3 = pvlib_clearsky_ghi(cal3.t_s, 1.0, site)
    two_days = np.concatenate([0.008 * ghi3[:24], 0.004 * ghi3[24:48]])
    assert_allclose(ClearSkyCurves(cal3, 1, site).at(two_days, np.arange(48, 72)),
                    0.004 * ghi3[48:72], rtol=1e-12)
    # every past step counts, the first one too: a 10 kW first step sets the scale
    spike = 0.004 * ghi[:20]
    spike[0] = 10.0
    assert_allclose(curves.at(spike, np.arange(20, 30)),
                    ghi[20:30] * 10.0 / ghi[:20].max(), rtol=1e-12)


def test_with_a_location_a_curve_exists_once_pv_was_measured_under_any_sun():
    # Denver, 10 July 2016, minute steps from 11:00 UTC: pvlib's clear sky is 0 until the
    # step at 11:45 (sunrise), then a few 1e-11 .. 1e-5 W/m² (the sun at the horizon)
    site = SiteLocation(39.742, -105.18)
    start = datetime(2016, 7, 10, 11, 0, tzinfo=UTC)
    cal = StepCalendar.of([start + timedelta(minutes=m) for m in range(180)], 1 / 60, 0)
    ghi = pvlib_clearsky_ghi(cal.t_s, 1 / 60, site)
    assert ghi[:45].max() == 0.0 and 0.0 < ghi[45] < ghi[46] < 1.0
    curves = ClearSkyCurves(cal, 14, site)
    # a sensor offset of 0.01 kW measured at night only: no curve (no division by a clear
    # sky of 0), and the forecaster holds the last value, finite
    night = np.full(45, 0.01)
    assert curves.at(night, np.arange(45, 60)) is None
    f = ClearSkyPersistenceForecaster(location=site)
    f.start(cal)
    block = f.forecast(PastData(night, np.full(45, 15.0), np.zeros(45), 20.0), 5)
    assert_allclose(block.pv_kw, np.full(5, 0.01))
    # the same offset measured up to 11:46: the curve is scaled to it, however small the
    # clear sky over the past (its peak is ghi[46], 3.4e-5 W/m², not 1 W/m²)
    dawn = np.full(47, 0.01)
    assert_allclose(curves.at(dawn, np.arange(47, 180)), ghi[47:180] * (0.01 / ghi[46]),
                    rtol=1e-12)


def test_without_a_location_one_day_of_past_is_enough_for_the_envelope():
    # 4 slots of 6 h; one day measured: 0, 0, 6, 1. Envelope: the day itself, smoothed
    # over 5 circular slots (of 4: slot i + 2 counted twice):
    #   slot 0: (6 + 1 + 0 + 0 + 6) / 5 = 2.6, slot 1: (1 + 0 + 0 + 6 + 1) / 5 = 1.6,
    #   slot 2: (0 + 0 + 6 + 1 + 0) / 5 = 1.4, slot 3: (0 + 6 + 1 + 0 + 0) / 5 = 1.4
    cal = _calendar(8)
    curves = ClearSkyCurves(cal, 14, None)
    day = np.array([0.0, 0.0, 6.0, 1.0])
    assert_allclose(curves.at(day, np.arange(8)), [2.6, 1.6, 1.4, 1.4] * 2)
    assert curves.at(day[:3], np.arange(8)) is None  # less than a day: no envelope
    # the forecaster: window of 1 step (1 h of 6-h steps); k = 1 / 1.4 (slot 3 is lit:
    # 1.4 > 0.1 x peak 2.6), times the envelope ahead (slots 0, 1): 2.6 / 1.4, 1.6 / 1.4
    f = ClearSkyPersistenceForecaster()
    f.start(cal)
    block = f.forecast(PastData(day, np.full(4, 15.0), 100.0 * day, 20.0), 2)
    assert_allclose(block.pv_kw, [2.6 / 1.4, 1.6 / 1.4])
    assert_allclose(block.ghi_w_m2, [260.0 / 1.4, 160.0 / 1.4])
    # with a step less, persistence of the last value
    short = f.forecast(PastData(day[:3], np.full(3, 15.0), 100.0 * day[:3], 20.0), 2)
    assert_allclose(short.pv_kw, [6.0, 6.0])
    assert_allclose(short.ghi_w_m2, [600.0, 600.0])


def test_without_a_location_a_slot_not_seen_yet_has_no_clear_sky():
    # the day of 23 local hours (Berlin, 2016-03-27): a day of hourly past has no 02:00
    from zoneinfo import ZoneInfo

    start = datetime(2016, 3, 26, 23, tzinfo=UTC)  # 00:00 local
    cal = StepCalendar.of([(start + timedelta(hours=i)).astimezone(ZoneInfo("Europe/Berlin"))
                           for i in range(30)], 1.0, 0)
    assert cal.slot[:24].tolist() == [0, 1, *range(3, 24), 0] and cal.slot[25] == 2
    pv = np.maximum(np.sin(np.pi * (cal.slot[:24] - 6) / 12), 0.0)
    cs = ClearSkyCurves(cal, 14, None).at(pv, np.arange(30))
    assert cs[25] == 0.0  # slot 2 unseen: no clear sky, not a made-up one
    f = ClearSkyPersistenceForecaster()
    f.start(cal)
    assert f.forecast(PastData(pv, np.full(24, 5.0), 100.0 * pv, 5.0), 3).pv_kw[1] == 0.0


def test_the_clear_sky_forecaster_describes_its_curve():
    at = ClearSkyPersistenceForecaster(window_h=2.0, location=SiteLocation(48.1, 11.6)).describe()
    assert at["clear_sky_curve"] == "pvlib clear-sky GHI (Haurwitz) at 48.100, 11.600"
    assert (at["name"], at["oracle"], at["window_h"], at["envelope_days"]) == (
        "clearsky-persistence", False, 2.0, 14)
    assert "over the last 2 h" in at["method"] and "clipped to [0, 1.2]" in at["method"]
    assert ClearSkyPersistenceForecaster().describe()["window_h"] == 1.0  # the last hour
    env = ClearSkyPersistenceForecaster(envelope_days=7).describe()
    assert env["clear_sky_curve"].startswith("envelope of the past 7 days of the same profile")


def _calendar(n: int, steps_per_day: int = 4, n_history: int = 0) -> StepCalendar:
    start = datetime(2016, 7, 1, tzinfo=UTC)
    dt_h = 24 / steps_per_day
    return StepCalendar.of([start + timedelta(hours=dt_h * i) for i in range(n)], dt_h,
                           n_history)


def test_the_calendar_knows_the_slot_of_the_day_from_local_time():
    cal = _calendar(6)
    assert cal.steps_per_day == 4 and cal.slot.tolist() == [0, 1, 2, 3, 0, 1]
    local = datetime(2016, 7, 1, 6, tzinfo=UTC).astimezone(
        timezone(timedelta(hours=-6)))  # 00:00 at UTC-06:00
    assert StepCalendar.of([local], 6.0, 0).slot.tolist() == [0]


def test_uploaded_forecasts_take_the_latest_issue_at_or_before_now():
    # rows sorted by issue time: (issued, target step, value)
    issued = np.array([0.0, 0.0, 10.0, 20.0])
    target = np.array([1, 2, 2, 2])
    values = np.array([5.0, 6.0, 7.0, 8.0])
    # at t = 10: target 1 issued at 0, target 2 issued at 10; target 3 has none
    assert_allclose(latest_issued(issued, target, values, 10.0, 1, 3), [5.0, 7.0, np.nan])
    assert_allclose(latest_issued(issued, target, values, 25.0, 2, 1), [8.0])


def test_the_uploaded_forecaster_falls_back_to_persistence_where_nothing_was_issued():
    cal = _calendar(4)
    t = cal.t_s
    fc = UploadedForecast(np.array([t[0], t[2]]), np.array([t[1], t[3]]),
                          np.array([4.0, 9.0]), np.array([30.0, np.nan]),
                          np.array([np.nan, np.nan]))
    f = UploadedForecaster(fc)
    f.start(cal)
    past = PastData(np.array([1.0]), np.array([20.0]), np.array([100.0]), 23.0)
    block = f.forecast(past, 3)  # at t_1: targets 1, 2, 3; the row for 3 is issued at t_2
    assert_allclose(block.pv_kw, [4.0, 1.0, 1.0])
    assert_allclose(block.temp_outdoor_c, [30.0, 20.0, 20.0])
    assert_allclose(block.ghi_w_m2, [100.0, 100.0, 100.0])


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
    cal = _calendar(96, steps_per_day=24)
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
    cal = _calendar(168, steps_per_day=24)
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
    cal = _calendar(120, steps_per_day=24)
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
    cal = _calendar(200, steps_per_day=96)  # 15-minute steps: 1 h is 4 steps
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
    cal = _calendar(120, steps_per_day=24)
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
    cal = _calendar(120, steps_per_day=24)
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
    cal = _calendar(60, steps_per_day=24)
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
    cal = _calendar(n_steps, steps_per_day=24)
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
    cal = _calendar(96, steps_per_day=24, n_history=30)  # the run starts at step 30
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
    cal = _calendar(120, steps_per_day=24)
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


# -- skill on held-back measured data ----------------------------------------------------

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


def test_uploaded_rows_outside_the_horizon_or_between_steps_are_not_used():
    # a row for target 4 is outside targets 1..3; it is never read
    assert_allclose(latest_issued(np.array([0.0, 0.0]), np.array([1, 4]), np.array([5.0, 6.0]),
                                  0.0, 1, 3), [5.0, np.nan, np.nan])
    cal = _calendar(4)
    t = cal.t_s
    # issued at t_0: one row for a time between t_1 and t_2 (not a step), one for t_2
    fc = UploadedForecast(np.array([t[0], t[0]]), np.array([t[1] + 60.0, t[2]]),
                          np.array([7.0, 0.0]), np.array([np.nan, np.nan]),
                          np.array([np.nan, 0.0]))
    f = UploadedForecaster(fc)
    f.start(cal)
    # at t_1 (night): measured pv 0.25 kW, ghi 0.5 W/m² before
    block = f.forecast(PastData(np.array([0.25]), np.array([15.0]), np.array([0.5]), 23.0), 2)
    assert_allclose(block.pv_kw, [0.25, 0.0])  # target 1: no step row -> persistence
    assert_allclose(block.ghi_w_m2, [0.5, 0.0])
    assert_allclose(block.temp_outdoor_c, [15.0, 15.0])
    # fallbacks counted per value: pv 1, temperature 2, ghi 1
    assert f.describe()["fallback_values"] == 4


def test_the_uploaded_forecaster_before_any_measurement_falls_back_to_zero_pv():
    cal = _calendar(3)
    fc = UploadedForecast(np.array([cal.t_s[0]]), np.array([cal.t_s[1]]), np.array([0.5]),
                          np.array([20.0]), np.array([0.75]))
    f = UploadedForecaster(fc)
    f.start(cal)
    empty = np.array([], dtype=np.float64)
    block = f.forecast(PastData(empty, empty, empty, 23.0), 2)  # at t_0: nothing measured
    assert_allclose(block.pv_kw, [0.0, 0.5])
    assert_allclose(block.ghi_w_m2, [0.0, 0.75])
    assert_allclose(block.temp_outdoor_c, [23.0, 20.0])


def test_the_uploaded_forecaster_describes_itself_as_no_oracle_with_its_source():
    cal = _calendar(2)
    fc = UploadedForecast(np.array([cal.t_s[0]] * 3), np.array([cal.t_s[1]] * 3),
                          np.array([1.0, 2.0, 3.0]), np.full(3, np.nan), np.full(3, np.nan))
    f = UploadedForecaster(fc, source={"file": "vendor.csv"})
    assert f.describe()["fallback_values"] == 0  # before start: nothing forecast yet
    f.start(cal)
    description = f.describe()
    method = description.pop("method")
    assert description == {"name": "uploaded", "oracle": False, "rows": 3,
                           "source": {"file": "vendor.csv"}, "fallback_values": 0}
    assert "latest issued_at <= t_k" in method and "persistence" in method
    assert f.name == "uploaded" and f.oracle is False


@pytest.mark.parametrize("steps", [1, 3])
def test_uploaded_rows_for_the_first_and_last_steps_are_used_and_later_ones_ignored(steps):
    cal = _calendar(steps)
    t = cal.t_s
    after_end = t[-1] + 6 * 3600.0
    fc = UploadedForecast(np.full(3, t[0]), np.array([t[0], t[-1], after_end]),
                          np.array([1.0, 3.0, 9.0]), np.full(3, np.nan), np.full(3, np.nan))
    f = UploadedForecaster(fc)
    f.start(cal)
    empty = np.array([], dtype=np.float64)
    block = f.forecast(PastData(empty, empty, empty, 23.0), steps)
    expected = [1.0, 0.0, 3.0] if steps == 3 else [3.0]  # one step: t_0 is also the last
    assert_allclose(block.pv_kw, expected)


def test_day_persistence_uses_only_day_old_steps_that_are_in_the_past():
    # 4 steps known, 2 per day: targets 4..7 read steps 2, 3; 6 and 7 lie after the past
    assert_allclose(day_persistence([1.0, 2.0, 3.0, 4.0], 2, 4, 0.0), [3.0, 4.0, 4.0, 4.0])
    # one step known: target 1 reads step -1 (none), target 2 step 0, target 3 step 1 (none)
    assert_allclose(day_persistence([5.0], 2, 3, 0.0), [5.0, 5.0, 5.0])
    assert_allclose(day_persistence([5.0, 6.0], 3, 3, 0.0), [6.0, 5.0, 6.0])


@pytest.mark.parametrize("name", ["persistence", "day-persistence"])
def test_the_persistence_forecasters_fall_back_hold_small_values_and_are_no_oracle(name):
    from dpflex.core.forecast.baselines import DayPersistenceForecaster, PersistenceForecaster

    f = PersistenceForecaster() if name == "persistence" else DayPersistenceForecaster()
    f.start(_calendar(8))
    empty = np.array([], dtype=np.float64)
    block = f.forecast(PastData(empty, empty, empty, 21.5), 2)  # nothing measured yet
    assert_allclose(block.pv_kw, [0.0, 0.0])
    assert_allclose(block.temp_outdoor_c, [21.5, 21.5])
    assert_allclose(block.ghi_w_m2, [0.0, 0.0])
    block = f.forecast(PastData(np.array([0.25]), np.array([-3.0]), np.array([0.5]), 21.5), 2)
    assert_allclose(block.pv_kw, [0.25, 0.25])  # dusk values are not lifted
    assert_allclose(block.temp_outdoor_c, [-3.0, -3.0])
    assert_allclose(block.ghi_w_m2, [0.5, 0.5])
    description = f.describe()
    assert description["name"] == name and description["oracle"] is False
    assert f.oracle is False


def test_diurnal_persistence_needs_a_full_day_and_one_step_and_stops_after_a_day():
    assert_allclose(diurnal_persistence([], 2, 2, 9.0), [9.0, 9.0])  # nothing known
    assert_allclose(diurnal_persistence([1.0, 2.0], 2, 2, 9.0), [2.0, 2.0])  # one day: hold
    # a day and a step: 4 + yesterday's change from step 0 (1) to steps 1, 2; target 5
    # lies more than a day ahead of step 2: plain persistence
    assert_allclose(diurnal_persistence([1.0, 2.0, 4.0], 2, 3, 9.0), [5.0, 7.0, 4.0])
