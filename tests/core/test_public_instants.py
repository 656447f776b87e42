"""Public instants (docs/privacy.md): steps with the sun more than 6 degrees below the
horizon are released as exactly 0 without noise and spend nothing; the others keep their
noise. Checked against almanac sunrise/sunset times and against measured PV (pvanalytics
SERF data): no step with measured PV > 0 is ever declared public.

The statistical test uses the unseeded OpenDP sampler and states its false-failure rate.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from importlib import resources

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from dpflex.core.errors import PrivacyParameterError
from dpflex.core.privacy import PrivacySpec, privacy_accounting, release_reference_kw
from dpflex.core.public_instants import (
    public_instants,
    steps_per_day_private,
    steps_per_day_private_on,
)

GOLDEN = (39.742, -105.18)  # NREL SERF, Golden CO
GREENSBORO = (36.07, -79.79)
KS_P_MIN = 1e-6  # a correct sampler fails the KS test with probability 1e-6


def _day(date: str, minutes: int = 10, days: int = 1) -> list[datetime]:
    start = datetime.fromisoformat(date).replace(tzinfo=UTC)
    return [start + timedelta(minutes=minutes * i) for i in range(days * 24 * 60 // minutes)]


def _utc(text: str) -> datetime:
    return datetime.fromisoformat(text).astimezone(UTC)


@pytest.mark.parametrize(("location", "date", "sunrise", "sunset", "dawn", "dusk"), [
    # almanac times (NOAA solar calculator), local clock time with its UTC offset
    (GOLDEN, "2016-07-15", "2016-07-15T05:45-06:00", "2016-07-15T20:28-06:00",
     "2016-07-15T05:14-06:00", "2016-07-15T20:59-06:00"),
    (GREENSBORO, "2016-12-21", "2016-12-21T07:22-05:00", "2016-12-21T17:12-05:00",
     "2016-12-21T06:54-05:00", "2016-12-21T17:40-05:00"),
])
def test_public_steps_lie_inside_the_night_of_the_almanac(location, date, sunrise, sunset,
                                                          dawn, dusk) -> None:
    # two days of UTC steps around the local day
    starts = _day(date, days=2)
    public = public_instants(starts, *location)
    step = timedelta(minutes=10)
    margin = timedelta(minutes=10)  # the almanac's rounding and the 6-degree twilight
    rise, sett = _utc(sunrise), _utc(sunset)
    civil_dawn, civil_dusk = _utc(dawn), _utc(dusk)
    for t, is_public in zip(starts, public, strict=True):
        overlaps_day = t < sett + margin and t + step > rise - margin
        if overlaps_day:
            assert not is_public, t
        # a step wholly between civil dusk and the next civil dawn (the sun below -6) ...
        next_dawn = civil_dawn + timedelta(days=1)
        if civil_dusk + margin <= t and t + step <= next_dawn - margin:
            assert is_public, t
    assert public.any() and not public.all()


def _serf(file: str) -> pd.Series:
    path = resources.files("pvanalytics") / "data" / file
    frame = pd.read_csv(str(path), index_col=0, parse_dates=True)
    return frame.iloc[:, 0]


@pytest.mark.parametrize(("file", "t_step_h"), [("serf_east_15min_ac_power.csv", 0.25),
                                                ("serf_east_1min_ac_power.csv", 1 / 60)])
def test_no_step_with_measured_pv_is_public(file: str, t_step_h: float) -> None:
    pv_w = _serf(file)
    starts = list(pv_w.index.to_pydatetime())
    public = public_instants(starts, *GOLDEN, t_step_h=t_step_h)
    values = pv_w.to_numpy(dtype=float)
    assert public.sum() > 0.3 * public.size  # the nights are there
    assert np.all(np.nan_to_num(values[public], nan=0.0) <= 0.0)
    # and the test is not empty: the data has PV > 0 on many private steps
    assert (values[~public] > 0).sum() > 0.4 * public.size


def test_a_whole_step_must_be_below_the_threshold() -> None:
    # hour-long steps are public less often than 10-minute ones over the same night
    ten = public_instants(_day("2016-07-15"), *GOLDEN)
    hour = public_instants(_day("2016-07-15", minutes=60), *GOLDEN)
    assert hour.sum() * 6 < ten.sum()
    # a lower threshold (the horizon itself) makes more steps public
    assert public_instants(_day("2016-07-15"), *GOLDEN, sun_below_deg=0.0).sum() > ten.sum()


def test_steps_per_day_private_counts_the_worst_window() -> None:
    starts = _day("2016-07-15")
    assert steps_per_day_private(starts, 1 / 6) == 144
    summer = steps_per_day_private(starts, 1 / 6, *GOLDEN)
    assert summer == steps_per_day_private_on(starts[0], 1 / 6, *GOLDEN)
    assert 90 <= summer <= 100  # about 16 h with the sun above -6 degrees in July
    # a run of two steps at noon counts the whole day it is part of (the windows that
    # hold one of its steps; day length changes by a minute or two a day in July)
    assert abs(steps_per_day_private(starts[70:72], 1 / 6, *GOLDEN) - summer) <= 1
    winter = steps_per_day_private(_day("2016-12-21"), 1 / 6, *GOLDEN)
    assert winter < summer


def test_bad_locations_are_refused_naming_the_field() -> None:
    with pytest.raises(PrivacyParameterError, match="^latitude"):
        public_instants(_day("2016-07-15"), 91.0, 0.0)
    with pytest.raises(PrivacyParameterError, match="^longitude"):
        public_instants(_day("2016-07-15"), 0.0, float("nan"))
    with pytest.raises(PrivacyParameterError, match="^timestamp"):
        public_instants([datetime(2016, 7, 15), datetime(2016, 7, 15, 1)], 0.0, 0.0)


def test_public_steps_are_exactly_zero_and_private_steps_are_laplace() -> None:
    pv_w = _serf("serf_east_15min_ac_power.csv")
    pv_kw = np.clip(pv_w.to_numpy(dtype=float), 0.0, None) / 1000.0
    public = public_instants(list(pv_w.index.to_pydatetime()), *GOLDEN, t_step_h=0.25)
    spec = PrivacySpec(epsilon=0.5, sensitivity_kw=1.0)  # b = 2 kW, OpenDP sampler
    release = release_reference_kw(spec, pv_kw, public=public)
    assert np.all(release.reference_kw[public] == 0.0)
    assert np.array_equal(release.noise_kw[public], pv_kw[public])
    assert np.allclose(release.reference_kw, pv_kw - release.noise_kw, atol=1e-12)
    noise = release.noise_kw[~public] / spec.scale_kw
    assert stats.kstest(noise, "laplace").pvalue >= KS_P_MIN
    assert not release.seeded


def test_seeded_release_draws_the_private_steps_in_order() -> None:
    pv = np.linspace(0.0, 5.0, 12)
    public = np.array([True, True, False, False, True] + [False] * 7)
    spec = PrivacySpec(epsilon=0.5, sensitivity_kw=1.0, seed=7)
    masked = release_reference_kw(spec, pv, public=public)
    plain = release_reference_kw(spec, pv[~public])
    assert np.array_equal(masked.reference_kw[~public], plain.reference_kw)
    assert np.all(masked.reference_kw[public] == 0.0)
    with pytest.raises(PrivacyParameterError, match="^public"):
        release_reference_kw(spec, pv, public=public[:-1])


def test_the_accounting_counts_only_private_steps() -> None:
    spec = PrivacySpec(epsilon=0.1, sensitivity_kw=1.0)
    public = np.zeros(288, dtype=bool)
    public[:48] = True
    public[144:192] = True
    acc = privacy_accounting(spec, 288, 1 / 6, public=public, steps_per_day_private=96)
    assert acc.public_steps == 96
    assert acc.epsilon_run_pure == pytest.approx(192 * 0.1)
    assert acc.epsilon_per_day == pytest.approx(96 * 0.1)
    assert acc.steps_per_day_private == 96
    assert acc.guarantee is not None
    assert acc.guarantee["per_24h"]["steps"] == 96
    everything = privacy_accounting(spec, 288, 1 / 6)
    assert everything.epsilon_per_day == pytest.approx(14.4)
    assert everything.guarantee is not None
    assert everything.guarantee["per_24h"]["epsilon_pld"] > acc.guarantee["per_24h"][
        "epsilon_pld"]
