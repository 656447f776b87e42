"""The clear-sky forecasters (docs/forecasts.md): envelope, index and persistence of the
index against values computed by hand on tiny series, and pvlib's clear sky."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.core.forecast import PastData, StepCalendar
from dpflex.core.forecast.clearsky import (
    ClearSkyCurves,
    ClearSkyPersistenceForecaster,
    SiteLocation,
    clearsky_envelope,
    clearsky_index,
    clearsky_persistence,
    day_index,
    pvlib_clearsky_ghi,
    smooth_daily,
)
from forecast_support import calendar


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
    cal = calendar(24, steps_per_day=8)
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
    cal = calendar(8)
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


def test_the_calendar_knows_the_slot_of_the_day_from_local_time():
    cal = calendar(6)
    assert cal.steps_per_day == 4 and cal.slot.tolist() == [0, 1, 2, 3, 0, 1]
    local = datetime(2016, 7, 1, 6, tzinfo=UTC).astimezone(
        timezone(timedelta(hours=-6)))  # 00:00 at UTC-06:00
    assert StepCalendar.of([local], 6.0, 0).slot.tolist() == [0]
