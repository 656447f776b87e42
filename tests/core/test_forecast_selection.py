"""``auto``: per lead, the candidate that beat persistence on the run's own past
(docs/forecasts.md).

The rule on tiny series (what is scored when, what is chosen, what the manifest says),
that it re-forecasts nothing, the night rule that funds every PV and GHI move, the exact
guarantee (summed |error| <= persistence's at every lead) on adversarial series and on
measured cloudy cases it was not tuned on.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone
from typing import Any

import numpy as np
import pytest

from dpflex.core.forecast import (
    PastData,
    SiteLocation,
    StepCalendar,
    build_forecaster,
    forecast_error_by_lead,
)
from dpflex.core.forecast.base import ForecastBlock
from dpflex.core.forecast.baselines import PersistenceForecaster
from dpflex.core.forecast.selection import (
    MARGIN,
    NIGHT,
    STAKE,
    WINDOW_H,
    WINDOW_MIN_STEPS,
    AutoForecaster,
    night_steps,
)
from dpflex.core.profile import Profile
from dpflex.scenarios.measured import measured_profile

H = 6


def _calendar(n: int, t_step_h: float = 1.0, n_history: int = 0) -> StepCalendar:
    start = datetime(2016, 7, 1, tzinfo=UTC)
    return StepCalendar.of([start + timedelta(hours=t_step_h * i) for i in range(n)],
                           t_step_h, n_history)


class _Told:
    """A candidate that forecasts ``values[target] + bias`` (a test fixture: the selector
    must learn from its scored past whether to trust it). Counts its calls."""

    oracle = False

    def __init__(self, name: str, values: np.ndarray, bias: float) -> None:
        self.name, self.values, self.bias = name, values, bias
        self.calls: list[int] = []

    def start(self, calendar: StepCalendar) -> None:
        self.steps = calendar.steps

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        self.calls.append(past.n)
        end = min(past.n + horizon_steps, self.steps)
        v = self.values[past.n:end] + self.bias
        return ForecastBlock(v.copy(), v.copy(), v.copy())

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


#: What persistence forecasts before anything is measured: PV and GHI 0, the outdoor
#: temperature the fallback handed to PastData (0 here too, so that the three variables
#: of these series are scored alike).
FIRST = {"pv_kw": 0.0, "ghi_w_m2": 0.0, "temp_outdoor_c": 0.0}
TEMP = "temp_outdoor_c"


def _run(f: AutoForecaster, values: np.ndarray, cal: StepCalendar, upto: int | None = None,
         variable: str = "pv_kw") -> np.ndarray:
    """Forecasts (K, H) of ``variable`` of every run step from the past only, as the closed
    loop asks (the three variables all measure ``values``)."""
    f.start(cal)
    n0, n = cal.n_history, cal.steps if upto is None else upto
    out = np.full((n - n0, H), np.nan)
    for g in range(n0, n):
        h = min(H, cal.steps - g)
        past = PastData(values[:g].copy(), values[:g].copy(), values[:g].copy(),
                        FIRST[TEMP])
        out[g - n0, :h] = getattr(f.forecast(past, h), variable)
    return out


def _ramp(n: int) -> np.ndarray:
    return np.asarray(10.0 + np.arange(n, dtype=np.float64), dtype=np.float64)


def _realized_excess_by_lead(fc: np.ndarray, values: np.ndarray, first: float = 0.0
                             ) -> np.ndarray:
    """Per lead: sum |e_auto| - sum |e_persistence| over every (origin, lead) pair of the run
    (persistence: the last measured value, ``first`` before any)."""
    n = values.shape[0]
    pers = np.concatenate([[first], values[:-1]])
    out = np.zeros(H)
    for h in range(H):
        k = np.arange(n - h)
        out[h] = float(np.sum(np.abs(fc[k, h] - values[k + h]))
                       - np.sum(np.abs(pers[k] - values[k + h])))
    return out


def test_temperature_is_persistence_until_validated_then_one_stake_then_the_gain():
    # a ramp (persistence is h + 1 off at lead h) and a candidate 0.5 off: the rule picks
    # it at lead h once the window holds min_pairs pairs of lead h (from origin
    # min_pairs + h; pair (o, h) is known at o + h + 1); two of its picks must be scored
    # before their gain exceeds GAIN_Z root sum of squares: from origin min_pairs + 2h + 2
    # the temperature forecast moves, first by the stake only, then by what the realized
    # gain covers, until it is the candidate's
    n = 96
    values = _ramp(n)
    good = _Told("good", values, 0.5)
    f = AutoForecaster([PersistenceForecaster(), good], horizon_steps=H)
    fc = _run(f, values, _calendar(n), variable=TEMP)
    need = f.min_pairs
    assert need == max(WINDOW_MIN_STEPS, round(WINDOW_H / 1.0))
    choices = f.choices(TEMP)
    for h in range(H):
        first = need + 2 * h + 2
        for k in range(n - h):
            pers = values[k - 1] if k else FIRST[TEMP]
            if k < first:
                assert choices[k][h] == "persistence", (k, h)
                assert fc[k, h] == pytest.approx(pers)
        # the first move is the stake: STAKE times persistence's window MAE (h + 1 kW)
        assert choices[first][h] == "good"
        assert fc[first, h] - (values[first - 1]) == pytest.approx(STAKE * (h + 1))
        # and at the end it is the candidate's forecast
        assert fc[n - H, h] == pytest.approx(values[n - H + h] + 0.5)
    # every lead gained over persistence
    assert np.all(_realized_excess_by_lead(fc, values, FIRST[TEMP]) < 0)


def test_without_a_location_pv_and_ghi_are_persistence_exactly():
    # the same good candidate: without the PV's location there is no night rule, no
    # certain gain and no stake, so nothing funds a move: persistence at every step and
    # lead, and the manifest says so
    n = 96
    values = _ramp(n)
    f = AutoForecaster([PersistenceForecaster(), _Told("good", values, 0.5)],
                       horizon_steps=H)
    for v in ("pv_kw", "ghi_w_m2"):
        fc = _run(f, values, _calendar(n), variable=v)
        for h in range(H):
            k = np.arange(n - h)
            np.testing.assert_array_equal(fc[k, h], np.concatenate([[0.0], values[:-1]])[k])
        assert {c for row in f.choices(v) for c in row if c} == {"persistence"}
        assert np.all(_realized_excess_by_lead(fc, values) == 0.0)
    d = f.describe()
    assert d["night_rule"]["location"] is None
    assert set(d["night_rule"]["status"].values()) == {"no location"}
    assert d["guarantee"]["pv_kw"].startswith("persistence exactly")
    assert d["guarantee"]["ghi_w_m2"].startswith("persistence exactly")
    assert "one stake" in d["guarantee"][TEMP]
    rows = d["selection"]["pv_kw"]["latest_choice"]
    assert all(r["rule_choice"] == "good" and r["budget"] == "no gain yet" for r in rows)


class _Traitor(_Told):
    """Before origin ``turn``: persistence moved 30 % of the way to the actual, with a
    seeded error of 0.1 kW (70 % of persistence's error: a small, steady gain); from it on
    40 kW off (ten times persistence's typical error)."""

    def __init__(self, name: str, values: np.ndarray, turn: int, seed: int) -> None:
        super().__init__(name, values, 0.0)
        self.turn = turn
        self.noise = np.random.default_rng(seed).normal(0.0, 0.1, values.shape[0])

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        end = min(past.n + horizon_steps, self.steps)
        actual = self.values[past.n:end]
        if past.n < self.turn:
            last = self.values[past.n - 1] if past.n else 0.0
            v = last + 0.3 * (actual - last) + self.noise[past.n:end]
        else:
            v = actual + 40.0
        return ForecastBlock(v.copy(), v.copy(), v.copy())


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("turn", [30, 45, 70])
def test_temperature_excess_error_over_persistence_is_at_most_the_one_stake_at_every_lead(
        seed, turn):
    # the temperature rule docs/forecasts.md states: at every lead the forecast used moves
    # from persistence only by what the realized gain (less the worst case of the forecasts
    # not scored yet) covers, or once by the stake; so sum |e_auto| - sum |e_persistence|
    # is at most the stake (STAKE x persistence's window MAE <= STAKE x its largest
    # error), whatever the data: here a candidate that earns trust, then turns against the
    # actual
    n = 110
    rng = np.random.default_rng(100 + seed)
    values = np.asarray(50.0 + np.cumsum(rng.normal(0.0, 4.0, n)), dtype=np.float64)
    f = AutoForecaster([PersistenceForecaster(), _Traitor("traitor", values, turn, seed)],
                       horizon_steps=H)
    fc = _run(f, values, _calendar(n), variable=TEMP)
    pers = np.concatenate([[FIRST[TEMP]], values[:-1]])
    worst_p = max(float(np.max(np.abs(pers[: n - h] - values[h:]))) for h in range(H))
    excess = _realized_excess_by_lead(fc, values, FIRST[TEMP])
    assert np.all(excess <= STAKE * worst_p + 1e-9), excess
    # not vacuous: the candidate was used before it turned, and without the budget (the
    # validated pick used as it is) the same run loses more than the stake at some lead
    assert "traitor" in {c for row in f.choices(TEMP)[:turn] for c in row}

    class Unbounded(AutoForecaster):
        def _allowed(self, v: str, n: int, h: int) -> tuple[float, str]:
            return float("inf"), "unbounded"

    u = Unbounded([PersistenceForecaster(), _Traitor("traitor", values, turn, seed)],
                  horizon_steps=H)
    assert np.any(_realized_excess_by_lead(_run(u, values, _calendar(n), variable=TEMP),
                                           values, FIRST[TEMP]) > STAKE * worst_p)


def test_a_candidate_that_is_not_better_by_the_margin_is_not_taken():
    # persistence's error on the ramp is h + 1 kW; a candidate off by (1 - MARGIN/2)(h+1)
    # at every lead beats it, but by less than the margin: never chosen once the window
    # has left the first origin (where persistence, knowing nothing, forecast 0 kW)
    n = 40
    values = _ramp(n)

    class Close(_Told):
        def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
            b = super().forecast(past, horizon_steps)
            off = (1 - MARGIN / 2) * (np.arange(b.pv_kw.shape[0]) + 1.0)
            return ForecastBlock(b.pv_kw + off, b.pv_kw + off, b.pv_kw + off)

    f = AutoForecaster([PersistenceForecaster(), Close("close", values, 0.0)],
                       horizon_steps=H)
    _run(f, values, _calendar(n), variable=TEMP)
    settled = f.min_pairs + H + 1
    assert {c for row in f.choices(TEMP)[settled:] for c in row if c} == {"persistence"}
    # the same candidate with twice the margin's advantage is taken
    class Better(Close):
        def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
            b = _Told.forecast(self, past, horizon_steps)
            off = (1 - 2 * MARGIN) * (np.arange(b.pv_kw.shape[0]) + 1.0)
            return ForecastBlock(b.pv_kw + off, b.pv_kw + off, b.pv_kw + off)

    f = AutoForecaster([PersistenceForecaster(), Better("better", values, 0.0)],
                       horizon_steps=H)
    _run(f, values, _calendar(n), variable=TEMP)
    assert f.choices(TEMP)[n - H][0] == "better"
    assert f.choices(TEMP)[n - 1][0] == "better"


def test_a_candidate_that_starts_losing_is_dropped_once_the_window_says_so():
    # good for 30 steps, then 30 kW off: persistence again as soon as the first bad
    # forecast is scored (the rule's gain and the window both turn)
    n = 60
    values = _ramp(n)

    class Turns(_Told):
        def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
            b = super().forecast(past, horizon_steps)
            bad = past.n >= 30
            v = b.pv_kw + (30.0 if bad else 0.0)
            return ForecastBlock(v, v, v)

    f = AutoForecaster([PersistenceForecaster(), Turns("turns", values, 0.2)],
                       horizon_steps=H)
    _run(f, values, _calendar(n), variable=TEMP)
    ch = f.choices(TEMP)
    assert ch[29][0] == "turns"
    assert all(ch[k][0] == "persistence" for k in range(31, n))


def test_night_pairs_are_no_evidence():
    # all zeros: every forecaster is right, no pair is informative, persistence stays
    n = 30
    values = np.zeros(n)
    f = AutoForecaster([PersistenceForecaster(), _Told("zero", values, 0.0)],
                       horizon_steps=H)
    _run(f, values, _calendar(n))
    assert {c for row in f.choices() for c in row if c} == {"persistence"}
    last = f.describe()["selection"]["pv_kw"]["latest_choice"][0]
    assert last["scored_pairs"] == 0 and last["validation_mae"] is None


def test_the_choice_at_step_k_ignores_every_actual_from_step_k_on():
    # perturb the actuals from step m on: every forecast issued at steps <= m is unchanged,
    # and so is every choice (the good candidate is told the same values both times)
    n, m = 40, 25
    values = _ramp(n)
    changed = values.copy()
    changed[m:] = 100.0 - changed[m:]
    runs = []
    for actual in (values, changed):
        f = AutoForecaster([PersistenceForecaster(), _Told("good", values, 0.5)],
                           horizon_steps=H)
        runs.append((_run(f, actual, _calendar(n), variable=TEMP), f.choices(TEMP)))
    (a, ca), (b, cb) = runs
    np.testing.assert_array_equal(a[: m + 1], b[: m + 1])
    assert ca[: m + 1] == cb[: m + 1]
    assert not np.array_equal(a, b)  # not vacuous: later forecasts do change


def test_each_candidate_forecasts_once_per_step_and_the_history_window_once():
    # incremental: no origin is forecast twice; with a history, the last REPLAY_DAYS of it
    # are issued once at the first run step (so the window is full from the start)
    n, hist = 24 * 5, 24 * 3
    values = _ramp(n)
    good = _Told("good", values, 0.5)
    f = AutoForecaster([PersistenceForecaster(), good], horizon_steps=H)
    _run(f, values, _calendar(n, n_history=hist))
    from dpflex.core.forecast.selection import REPLAY_DAYS
    assert good.calls == list(range(hist - REPLAY_DAYS * 24, n))
    assert f.choices(TEMP)[0][0] == "good"  # the replayed history is evidence already


def test_the_manifest_says_what_was_chosen_per_lead_and_why_and_the_shares():
    n = 48
    values = _ramp(n)
    f = AutoForecaster([PersistenceForecaster(), _Told("good", values, 0.5)],
                       horizon_steps=H)
    _run(f, values, _calendar(n), variable=TEMP)
    d = f.describe()
    assert d["name"] == "auto" and d["oracle"] is False
    assert d["candidates"] == ["persistence", "good"]
    assert (d["window_h"], d["margin"], d["min_pairs"]) == (WINDOW_H, MARGIN, f.min_pairs)
    pv = d["selection"][TEMP]
    rows = pv["latest_choice"]
    assert [r["lead_steps"] for r in rows] == list(range(H))
    for r in rows:
        # at the last step with lead h the rule picks the good candidate (0.5 against
        # h + 1) and has gained with it; it is used unless the realized gain is spent on
        # the forecasts still pending (lead 4 here: what is left is 0 to rounding)
        assert r["rule_choice"] == "good"
        assert r["budget"] == "realized gain" and r["realized_gain"] > 0
        if r["chosen"] == "persistence":
            assert r["allowed_deviation"] == 0.0 and "nothing is left" in r["why"]
            continue
        assert r["chosen"] == "good"
        assert r["validation_mae"] == pytest.approx(0.5)
        assert r["persistence_validation_mae"] == pytest.approx(r["lead_steps"] + 1.0)
        assert r["scored_pairs"] == f.min_pairs
        assert "below persistence" in r["why"]
        assert r["allowed_deviation"] > 0
    assert [r["chosen"] for r in rows].count("good") >= H - 1
    # shares over the run: lead 0 used persistence on the first min_pairs + 2 steps (the
    # rule's picks validated once two are scored)
    assert pv["share_of_steps_by_lead"][0]["persistence"] == pytest.approx(
        (f.min_pairs + 2) / n)
    assert sum(pv["share_of_steps"].values()) == pytest.approx(1.0)


def test_auto_refuses_an_oracle_and_needs_persistence():
    values = _ramp(5)
    perfect = build_forecaster("perfect", actual_pv_kw=values, actual_temp_outdoor_c=values,
                               actual_ghi_w_m2=values, horizon_steps=H)
    with pytest.raises(ValueError, match="oracle"):
        AutoForecaster([PersistenceForecaster(), perfect])
    with pytest.raises(ValueError, match="persistence"):
        AutoForecaster([_Told("x", values, 0.0)])


def test_built_by_name_its_candidates_are_the_realistic_ones_and_uploaded_only_if_given():
    from dpflex.core.forecast import UploadedForecast

    z = np.zeros(3)
    f = build_forecaster("auto", actual_pv_kw=z, actual_temp_outdoor_c=z, actual_ghi_w_m2=z,
                         horizon_steps=H)
    assert f.describe()["candidates"] == ["persistence", "day-persistence",
                                          "clearsky-persistence", "ml"]
    up = UploadedForecast(np.array([0.0]), np.array([0.0]), np.array([1.0]),
                          np.array([np.nan]), np.array([np.nan]))
    f = build_forecaster("auto", actual_pv_kw=z, actual_temp_outdoor_c=z, actual_ghi_w_m2=z,
                         horizon_steps=H, uploaded=up)
    assert f.describe()["candidates"][-1] == "uploaded"
    # the location reaches the night rule (and clear sky)
    f = build_forecaster("auto", actual_pv_kw=z, actual_temp_outdoor_c=z, actual_ghi_w_m2=z,
                         horizon_steps=H, location=GOLDEN)
    d = f.describe()
    assert d["night_rule"]["location"] == {"latitude": 39.742, "longitude": -105.18}
    assert {getattr(c, "location", GOLDEN) for c in f.candidates} == {GOLDEN}


# -- the night rule: the certain gain that funds every PV and GHI move --------------------------

#: NREL SERF, Golden CO; the calendar keeps its local standard time (UTC-07:00).
GOLDEN = SiteLocation(39.742, -105.18)


def _golden_calendar(days: int, t_step_h: float = 0.5, n_history: int = 0) -> StepCalendar:
    start = datetime(2016, 7, 1, tzinfo=timezone(timedelta(hours=-7)))
    n = round(days * 24 / t_step_h)
    return StepCalendar.of([start + timedelta(hours=t_step_h * i) for i in range(n)],
                           t_step_h, n_history)


def _pv_series(cal: StepCalendar, seed: int) -> np.ndarray:
    """Synthetic PV [kW]: 0 at every night step (the sun more than 6 degrees below the
    horizon over the whole step), between 5 and 45 kW with seeded clouds by day, and
    0.001 kW at each last day step before a night (so the night rule's gain at lead 0 is
    tiny: a lost stake there is not recouped)."""
    night = night_steps(cal, GOLDEN)
    rng = np.random.default_rng(seed)
    hour = (cal.t_s / 3600.0 - 7.0) % 24.0
    shape = np.clip(np.sin(np.pi * (hour - 4.5) / 15.5), 0.0, None)
    values = 5.0 + 40.0 * shape * rng.uniform(0.3, 1.0, cal.steps)
    values[night] = 0.0
    values[:-1][~night[:-1] & night[1:]] = 0.001
    return np.asarray(values, dtype=np.float64)


def _persistence_of(values: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.maximum(values[:-1], 0.0)])


def _sums_by_lead(fc: np.ndarray, values: np.ndarray) -> list[tuple[float, float]]:
    """Per lead: (sum |e_auto|, sum |e_persistence|) over every (origin, lead) pair."""
    pers = _persistence_of(values)
    n = values.shape[0]
    out = []
    for h in range(H):
        k = np.arange(n - h)
        out.append((float(np.sum(np.abs(fc[k, h] - values[k + h]))),
                    float(np.sum(np.abs(pers[k] - values[k + h])))))
    return out


def test_night_steps_are_the_public_instants_of_the_location():
    # the same rule and code as the privacy release's public instants
    from dpflex.core.public_instants import public_instants

    cal = _golden_calendar(2)
    start = datetime(2016, 7, 1, tzinfo=timezone(timedelta(hours=-7)))
    stamps = [start + timedelta(hours=0.5 * i) for i in range(cal.steps)]
    night = night_steps(cal, GOLDEN)
    np.testing.assert_array_equal(night, public_instants(stamps, 39.742, -105.18,
                                                         t_step_h=0.5))
    assert 0 < night.sum() < cal.steps
    assert not night_steps(cal, None).any()


def test_with_a_location_night_targets_are_zero_and_only_realized_gains_fund_a_move():
    # a perfect candidate: the night rule says 0 wherever the target step is night and
    # persistence is > 0; no other move at lead h before a night forecast of lead h is
    # scored (no stake); after that the validated candidate is used within the budget,
    # and the summed error is below persistence's at every lead
    cal = _golden_calendar(4)
    values = _pv_series(cal, 1)
    night = night_steps(cal, GOLDEN)
    f = AutoForecaster([PersistenceForecaster(), _Told("good", values, 0.0)],
                       horizon_steps=H, location=GOLDEN)
    fc = _run(f, values, cal)
    pers = _persistence_of(values)
    choices = f.choices()
    n = cal.steps
    for h in range(H):
        k = np.arange(n - h)
        at_night = night[k + h]
        np.testing.assert_array_equal(fc[k[at_night], h], 0.0)
        gains = k[at_night & (pers[k] > 0)]
        assert gains.size and all(choices[o][h] == NIGHT for o in gains)
        funded_from = int(gains[0]) + h + 1  # the first night forecast of lead h is scored
        day = k[~at_night & (k < funded_from)]
        np.testing.assert_array_equal(fc[day, h], pers[day])
        assert "good" in {choices[o][h] for o in range(funded_from, n - h)}
    for auto, persistence in _sums_by_lead(fc, values):
        assert auto < persistence
    d = f.describe()
    assert d["night_rule"]["status"] == {"pv_kw": "on", "ghi_w_m2": "on"}
    assert d["guarantee"]["pv_kw"].startswith("skill >= 0 exactly")
    assert d["night_rule"]["location"] == {"latitude": 39.742, "longitude": -105.18}


class _Adversary:
    """Writes the actual of each step after every forecast of it was issued: the base
    series, unless the forecasts auto used for it moved from persistence all the same way;
    then the actual lies on persistence's far side of every one of them (each move loses
    its whole size). Night steps stay 0 (the night rule's premise), and so do the day steps
    just before a night (0.001)."""

    def __init__(self, base: np.ndarray, night: np.ndarray) -> None:
        self.base, self.night = base, night
        self.punished = 0

    def actual(self, g: int, fc: np.ndarray, y: np.ndarray) -> float:
        if self.night[g] or (g + 1 < self.night.shape[0] and self.night[g + 1]):
            return float(self.base[g])
        ups, downs = [], []
        for h in range(min(H, g + 1)):
            o = g - h
            p = max(float(y[o - 1]), 0.0) if o else 0.0
            if fc[o, h] > p:
                ups.append(p)
            elif fc[o, h] < p:
                downs.append(p)
        if ups and not downs:
            self.punished += 1
            return max(min(ups) - 1.0, 0.0)
        if downs and not ups:
            self.punished += 1
            return max(downs) + 1.0
        return float(self.base[g])


def _adversarial_run(f: AutoForecaster, cal: StepCalendar, seed: int
                     ) -> tuple[np.ndarray, np.ndarray, _Adversary]:
    base = _pv_series(cal, seed)
    adversary = _Adversary(base, night_steps(cal, GOLDEN))
    f.start(cal)
    n = cal.steps
    y = np.zeros(n)
    fc = np.full((n, H), np.nan)
    for g in range(n):
        past = PastData(y[:g].copy(), y[:g].copy(), y[:g].copy(), FIRST[TEMP])
        fc[g, : min(H, n - g)] = f.forecast(past, min(H, n - g)).pv_kw
        y[g] = adversary.actual(g, fc, y)
    return fc, y, adversary


def _adversarial_auto(cls: type[AutoForecaster], cal: StepCalendar, seed: int
                      ) -> AutoForecaster:
    # the candidate is told the base series (what the actual is while auto does not move)
    # and a short window, so that auto trusts it often
    return cls([PersistenceForecaster(), _Told("good", _pv_series(cal, seed), 0.0)],
               horizon_steps=H, location=GOLDEN, window_h=3.0)


@pytest.mark.parametrize("seed", range(4))
def test_when_every_move_from_persistence_is_wrong_auto_still_never_loses(seed):
    # the guarantee of docs/forecasts.md, exactly: summed |e_auto| <= summed
    # |e_persistence| at every lead, on a series written against every move auto makes
    # (the night actuals 0)
    cal = _golden_calendar(5)
    f = _adversarial_auto(AutoForecaster, cal, seed)
    fc, y, adversary = _adversarial_run(f, cal, seed)
    for auto, persistence in _sums_by_lead(fc, y):
        assert auto <= persistence, (auto, persistence)
    # not vacuous: auto did move from persistence by day, and nearly every move lost its
    # whole size (the others: moves of both signs at one target, or the step before dusk)
    night = night_steps(cal, GOLDEN)
    pers = _persistence_of(y)
    moves = lost = 0
    for h in range(H):
        k = np.arange(cal.steps - h)
        moved = k[(fc[k, h] != pers[k]) & ~night[k + h]]
        size = np.abs(fc[moved, h] - pers[moved])
        loss = np.abs(fc[moved, h] - y[moved + h]) - np.abs(pers[moved] - y[moved + h])
        moves += moved.size
        lost += int(np.sum(loss >= size - 1e-9))
    assert moves > 50 and lost >= 0.9 * moves and adversary.punished > 0


class _StakeMutant(AutoForecaster):
    """The lossy seed restored for PV: once, before any gain, a stake of STAKE times
    persistence's window MAE."""

    def _allowed(self, v: str, n: int, h: int) -> tuple[float, str]:
        if (self._out_gain[v][h] == 0.0 and self._pending_exposure(v, n, h) == 0.0
                and not self._staked[v][h]):
            s = self._scores[("persistence", v)]
            pairs = len(s.pairs[h])
            return STAKE * (s.sum_p[h] / pairs if pairs else 0.0), "stake"
        return super()._allowed(v, n, h)


class _UnrealizedMutant(AutoForecaster):
    """Moves funded before the forecasts already moved are scored: their worst case is
    not held back."""

    def _pending_exposure(self, v: str, n: int, h: int) -> float:
        return 0.0


@pytest.mark.parametrize("mutant", [_StakeMutant, _UnrealizedMutant])
def test_the_adversary_beats_a_stake_or_a_budget_spent_before_realization(mutant):
    # the same adversarial series: either way of funding a move with what is not a
    # realized gain loses to persistence at some lead for some seed
    cal = _golden_calendar(5)
    lost = []
    for seed in range(4):
        fc, y, _ = _adversarial_run(_adversarial_auto(mutant, cal, seed), cal, seed)
        lost.append(any(auto > persistence for auto, persistence in _sums_by_lead(fc, y)))
    assert any(lost)


def test_a_positive_night_reading_switches_the_night_rule_off_and_the_manifest_says_so():
    # a meter offset: 0.5 kW at one night step. From the next origin on, no forecast is
    # set to 0 by the night rule for pv_kw (GHI, measured 0, keeps it); the guarantee turns
    # into the stated bound (at most the night forecasts issued before the switch whose
    # actual was > 0), which holds
    cal = _golden_calendar(4)
    values = _pv_series(cal, 2)
    night = night_steps(cal, GOLDEN)
    bad = int(np.flatnonzero(night)[20])  # in the second night
    ghi = values.copy()
    values[bad] = 0.5
    f = AutoForecaster([PersistenceForecaster(), _Told("good", values, 0.0)],
                       horizon_steps=H, location=GOLDEN)
    f.start(cal)
    fc = np.full((cal.steps, H), np.nan)
    for g in range(cal.steps):
        h = min(H, cal.steps - g)
        past = PastData(values[:g].copy(), values[:g].copy(), ghi[:g].copy(), FIRST[TEMP])
        fc[g, :h] = f.forecast(past, h).pv_kw
    choices = f.choices()
    assert NIGHT in {c for row in choices[:bad + 1] for c in row}
    assert NIGHT not in {c for row in choices[bad + 1:] for c in row}
    assert NIGHT in {c for row in f.choices("ghi_w_m2")[bad + 1:] for c in row}
    d = f.describe()
    rule = d["night_rule"]
    assert rule["status"] == {"pv_kw": "switched off", "ghi_w_m2": "on"}
    assert rule["switched_off"]["pv_kw"] == {"at_run_step": bad, "off_from_run_step": bad + 1,
                                             "actual": 0.5}
    assert d["guarantee"]["pv_kw"].startswith("the night rule was switched off from run "
                                              f"step {bad + 1}")
    assert d["guarantee"]["ghi_w_m2"].startswith("skill >= 0 exactly")
    for (auto, persistence), bound in zip(_sums_by_lead(fc, values),
                                          rule["night_loss_bound_by_lead"]["pv_kw"],
                                          strict=True):
        assert auto - persistence <= bound + 1e-9 * persistence
    # a positive reading in the history switches the rule off before the run's first step
    hist = 2 * cal.steps_per_day
    f = AutoForecaster([PersistenceForecaster()], horizon_steps=H, location=GOLDEN)
    _run(f, values, _golden_calendar(4, n_history=hist))
    assert f.describe()["night_rule"]["switched_off"]["pv_kw"]["at_run_step"] == bad - hist
    assert NIGHT not in {c for row in f.choices() for c in row}


# -- measured cloudy cases -------------------------------------------------------------------

def _forecasts(name: str, p: Profile, history_days: int = 0,
               location: SiteLocation | None = None) -> tuple[Any, np.ndarray, np.ndarray]:
    """``name`` forecasting every run step from the past only: the forecaster, its PV
    forecasts (K, H) and persistence's (K,) (nan before anything is measured)."""
    spd = round(24 / p.t_step_h)
    n_hist = history_days * spd
    cal = StepCalendar.of(p.timestamp, p.t_step_h, n_hist)
    f = build_forecaster(name, actual_pv_kw=p.pv_kw, actual_temp_outdoor_c=p.temp_outdoor_c,
                         actual_ghi_w_m2=p.ghi_w_m2, horizon_steps=H, location=location)
    f.start(cal)
    fc = np.full((p.steps - n_hist, H), np.nan)
    for g in range(n_hist, p.steps):
        h = min(H, p.steps - g)
        fc[g - n_hist, :h] = f.forecast(PastData(
            p.pv_kw[:g].copy(), p.temp_outdoor_c[:g].copy(), p.ghi_w_m2[:g].copy(), 23.0),
            h).pv_kw
    pers = np.concatenate([[np.nan] if n_hist == 0 else p.pv_kw[n_hist - 1:n_hist],
                           p.pv_kw[n_hist:-1]])
    return f, fc, pers


def _lead_errors(name: str, p: Profile, history_days: int = 0,
                 location: SiteLocation | None = None) -> list[dict[str, Any]]:
    """Error per lead of ``name`` forecasting every run step from the past only."""
    _, fc, pers = _forecasts(name, p, history_days, location)
    n_hist = p.steps - fc.shape[0]
    return forecast_error_by_lead(fc, p.pv_kw[n_hist:], pers, float(p.pv_kw.max()))


def _skill_by_lead(name: str, p: Profile, history_days: int = 0) -> list[float]:
    """Skill per lead of ``name`` forecasting every run step from the past only."""
    return [float(e["skill"]) for e in _lead_errors(name, p, history_days)]


def _auto_never_worse(p: Profile, location: SiteLocation) -> tuple[list[float], Any]:
    """auto's PV skill per lead at the profile's location (and the forecaster), after
    checking the guarantee of docs/forecasts.md: while every night actual is <= 0 its
    summed absolute error is at most persistence's at every lead, exactly; once a night
    actual > 0 switched the night rule off, the excess is at most the manifest's bound.
    Either way the skill measured is >= 0 at every lead on these cases."""
    f, fc, pers = _forecasts("auto", p, location=location)
    rule = f.describe()["night_rule"]
    errors = forecast_error_by_lead(fc, p.pv_kw, pers, float(p.pv_kw.max()))
    for h, e in enumerate(errors):
        k = np.arange(1, p.steps - h)  # from origin 1: persistence knows a value
        auto = float(np.sum(np.abs(fc[k, h] - p.pv_kw[k + h])))
        persistence = float(np.sum(np.abs(pers[k] - p.pv_kw[k + h])))
        if rule["status"]["pv_kw"] == "on":
            assert auto <= persistence, (h, auto, persistence)
        else:
            bound = rule["night_loss_bound_by_lead"]["pv_kw"][h]
            assert auto - persistence <= bound + 1e-9 * persistence, (h, auto, persistence)
        assert e["skill"] >= 0.0, (h, e)
    return [float(e["skill"]) for e in errors], f


def _case(site: str, pv: str, start: str, days: int, t_step_min: int) -> Profile:
    return _located((site, pv, start, days, t_step_min))[0]


def _located(case: tuple[str, str, str, int, int]) -> tuple[Profile, SiteLocation]:
    """The case's profile and its location: the weather site's, whose local standard
    clock the profile keeps (SERF PV under another site's weather is aligned to that
    clock, docs/data.md)."""
    site, pv, start, days, t_step_min = case
    mp = measured_profile(weather_site=site, pv_source=pv, start=start, days=days,
                          t_step_min=t_step_min, n_buildings=100)
    weather = mp.manifest["sources"][0]  # type: ignore[index]
    return mp.profile, SiteLocation(float(weather["latitude"]), float(weather["longitude"]))


#: The tuning case (window, margin and z were chosen on it alone): NREL SERF in Golden
#: CO, measured PV, September 11-13 2016, 15-min steps, 3 days, no history;
#: clear-sky persistence loses to persistence there at leads 0-4.
TUNING = ("golden", "serf_east", "09-11", 3, 15)


def test_on_the_tuning_case_clear_sky_persistence_loses_and_auto_never_does():
    p, location = _located(TUNING)
    cs = _skill_by_lead("clearsky-persistence", p)
    assert min(cs) < -0.1  # the case is one where always choosing clear sky is wrong
    _auto_never_worse(p, location)
    # without the location: no night rule, nothing funds a move: persistence exactly
    assert _skill_by_lead("auto", p) == [0.0] * H


#: Cases neither the tuning case nor the development set touched (the development set:
#: SERF 15-min from 07-31, 08-05, 08-23, 09-29, 10-06; SERF 60-min from 08-23, 09-11,
#: 10-06; pvlib-modelled Greensboro 01-15 (15 min) and 03-10 (60 min), Sand Point 11-10
#: (15 min) and 06-01 (60 min), Miami 06-15 (15 min) and 12-05 (60 min); short SERF
#: 09-20 (1 day), 08-15 (2 days), Sand Point 10-01 (2 days, 60 min), chose the window,
#: the margin, z and the gate). Other days of the measured SERF PV, other sites and
#: seasons of the TMY files with PV modelled from their own irradiance, 10-, 15- and
#: 30-min steps, 1- to 3-day profiles, all without history; the first seven are cases
#: where clear-sky persistence loses to persistence at some lead. The budget (gain_z,
#: stake) was set after the first seven and SERF 07-08 (where the previous gate, "the
#: rule's picks gained anything", lost 0.0007 at lead 1: a gain of 0.13 kW let through
#: a 5 kW loss). The night rule replaced the stake for PV and GHI with no setting changed;
#: each case runs at its weather site's location. On the pvlib-modelled cases at 10 and
#: 15 min (Greensboro 07-01, Miami 10-20, Sand Point 12-01) the hourly TMY irradiance,
#: interpolated, is > 0 at some night steps: the night rule switches itself off there.
UNSEEN_CLOUDY = [
    ("golden", "serf_east", "08-27", 3, 15),
    ("golden", "serf_east", "10-10", 3, 15),
    ("golden", "serf_east", "07-24", 3, 15),
    ("greensboro", "pvlib_model", "07-01", 3, 15),
    ("sand_point", "pvlib_model", "04-10", 3, 15),
    ("sand_point", "pvlib_model", "08-15", 3, 30),
    ("golden", "serf_east", "07-18", 2, 15),
]
UNSEEN_MORE = [
    ("golden", "serf_east", "07-08", 3, 15),
    ("golden", "serf_east", "07-11", 3, 15),
    ("golden", "serf_east", "07-05", 3, 10),
    ("golden", "serf_east", "08-20", 2, 10),
    ("miami", "pvlib_model", "10-20", 3, 10),
    ("greensboro", "serf_east", "09-05", 3, 15),
]


@pytest.mark.parametrize("case", UNSEEN_CLOUDY, ids=lambda c: "-".join(map(str, c)))
def test_auto_is_never_worse_than_persistence_at_any_lead_on_unseen_cloudy_cases(case):
    p, location = _located(case)
    assert min(_skill_by_lead("clearsky-persistence", p)) < 0.0
    _auto_never_worse(p, location)


@pytest.mark.parametrize("case", UNSEEN_MORE, ids=lambda c: "-".join(map(str, c)))
def test_auto_is_never_worse_on_ten_minute_steps_other_sites_and_the_old_losses(case):
    _auto_never_worse(*_located(case))


@pytest.mark.parametrize("case", [("golden", "serf_east", "09-08", 1, 15),
                                  ("sand_point", "pvlib_model", "12-01", 1, 10),
                                  ("miami", "pvlib_model", "03-15", 2, 60),
                                  ("golden", "serf_east", "07-14", 3, 60)],
                         ids=lambda c: "-".join(map(str, c)))
def test_auto_on_short_profiles_and_hourly_steps_without_history_is_no_worse(case):
    # one day: nothing but persistence and the night rule (no candidate is used before
    # a day is known)
    _, f = _auto_never_worse(*_located(case))
    if case[3] == 1:
        assert {c for row in f.choices() for c in row if c} <= {"persistence", NIGHT}


def test_a_default_run_manifest_says_auto_chose_what_per_lead_and_why():
    import json

    from dpflex.core.controllers import ControlSpec
    from dpflex.core.fleet_gen import generate_fleet
    from dpflex.core.privacy import PrivacySpec
    from dpflex.services.run_execution import execute_run

    mp = measured_profile(weather_site="golden", start="08-27", days=2, t_step_min=60,
                          n_buildings=8)
    out = execute_run(generate_fleet(8, seed=8), mp.profile,
                      PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=1),
                      ControlSpec(controller="greedy"))
    fc = json.loads(json.dumps(out.manifest["forecast"]))  # JSON as written
    assert fc["forecaster"] == "auto" and fc["oracle"] is False
    sel = fc["settings"]["selection"]["pv_kw"]
    assert sum(sel["share_of_steps"].values()) == pytest.approx(1.0)
    rows = sel["latest_choice"]
    assert [r["lead_steps"] for r in rows] == list(range(len(rows))) and rows
    for r in rows:
        assert r["chosen"] in fc["settings"]["candidates"]
        assert {"validation_mae", "persistence_validation_mae", "scored_pairs",
                "rule_choice", "rule_gain", "why"} <= set(r)
    assert set(fc["settings"]["selection"]) == {"pv_kw", "temp_outdoor_c", "ghi_w_m2"}
    # what is guaranteed, per variable, and the night rule's state (this run is given no
    # location: PV and GHI are persistence exactly)
    assert fc["settings"]["night_rule"]["status"] == {"pv_kw": "no location",
                                                     "ghi_w_m2": "no location"}
    assert fc["settings"]["guarantee"]["pv_kw"].startswith("persistence exactly")
    assert "one stake" in fc["settings"]["guarantee"]["temp_outdoor_c"]
