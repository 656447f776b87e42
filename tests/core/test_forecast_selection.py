"""``auto``: per lead, the candidate that beat persistence on the run's own past
(docs/forecasts.md).

The rule on tiny series (what is scored when, what is chosen, what the manifest says),
that it re-forecasts nothing, and its skill on measured cloudy cases it was not tuned on.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest

from dpflex.core.forecast import PastData, StepCalendar, build_forecaster, forecast_error_by_lead
from dpflex.core.forecast.base import ForecastBlock
from dpflex.core.forecast.baselines import PersistenceForecaster
from dpflex.core.forecast.selection import (
    MARGIN,
    STAKE,
    WINDOW_H,
    WINDOW_MIN_STEPS,
    AutoForecaster,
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


def _run(f: AutoForecaster, values: np.ndarray, cal: StepCalendar, upto: int | None = None
         ) -> np.ndarray:
    """Forecasts (K, H) of every run step from the past only, as the closed loop asks."""
    f.start(cal)
    n0, n = cal.n_history, cal.steps if upto is None else upto
    out = np.full((n - n0, H), np.nan)
    for g in range(n0, n):
        h = min(H, cal.steps - g)
        past = PastData(values[:g].copy(), values[:g].copy(), values[:g].copy(), 20.0)
        out[g - n0, :h] = f.forecast(past, h).pv_kw
    return out


def _ramp(n: int) -> np.ndarray:
    return np.asarray(10.0 + np.arange(n, dtype=np.float64), dtype=np.float64)


def _realized_excess_by_lead(fc: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per lead: sum |e_auto| - sum |e_persistence| over every (origin, lead) pair of the run
    (persistence: the last measured value, 0 before any)."""
    n = values.shape[0]
    pers = np.concatenate([[0.0], values[:-1]])
    out = np.zeros(H)
    for h in range(H):
        k = np.arange(n - h)
        out[h] = float(np.sum(np.abs(fc[k, h] - values[k + h]))
                       - np.sum(np.abs(pers[k] - values[k + h])))
    return out


def test_persistence_until_the_rules_picks_are_validated_then_one_stake_then_the_gain():
    # a ramp (persistence is h + 1 kW off at lead h) and a candidate 0.5 kW off: the rule
    # picks it at lead h once the window holds min_pairs pairs of lead h (from origin
    # min_pairs + h; pair (o, h) is known at o + h + 1); two of its picks must be scored
    # before their gain exceeds GAIN_Z root sum of squares: from origin min_pairs + 2h + 2
    # the forecast moves, first by the stake only, then by what the realized gain covers,
    # until it is the candidate's
    n = 96
    values = _ramp(n)
    good = _Told("good", values, 0.5)
    f = AutoForecaster([PersistenceForecaster(), good], horizon_steps=H)
    fc = _run(f, values, _calendar(n))
    need = f.min_pairs
    assert need == max(WINDOW_MIN_STEPS, round(WINDOW_H / 1.0))
    choices = f.choices()
    for h in range(H):
        first = need + 2 * h + 2
        for k in range(n - h):
            pers = values[k - 1] if k else 0.0
            if k < first:
                assert choices[k][h] == "persistence", (k, h)
                assert fc[k, h] == pytest.approx(pers)
        # the first move is the stake: STAKE times persistence's window MAE (h + 1 kW)
        assert choices[first][h] == "good"
        assert fc[first, h] - (values[first - 1]) == pytest.approx(STAKE * (h + 1))
        # and at the end it is the candidate's forecast
        assert fc[n - H, h] == pytest.approx(values[n - H + h] + 0.5)
    # every lead gained over persistence
    assert np.all(_realized_excess_by_lead(fc, values) < 0)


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
def test_realized_excess_error_over_persistence_is_at_most_the_one_stake_at_every_lead(
        seed, turn):
    # the rule docs/forecasts.md states: at every lead the forecast used moves from
    # persistence only by what the realized gain (less the worst case of the forecasts not
    # scored yet) covers, or once by the stake; so sum |e_auto| - sum |e_persistence| is
    # at most the stake (STAKE x persistence's window MAE <= STAKE x its largest error),
    # whatever the data: here a candidate that earns trust, then turns against the actual
    n = 110
    rng = np.random.default_rng(100 + seed)
    values = np.asarray(50.0 + np.cumsum(rng.normal(0.0, 4.0, n)), dtype=np.float64)
    f = AutoForecaster([PersistenceForecaster(), _Traitor("traitor", values, turn, seed)],
                       horizon_steps=H)
    fc = _run(f, values, _calendar(n))
    pers = np.concatenate([[0.0], values[:-1]])
    worst_p = max(float(np.max(np.abs(pers[: n - h] - values[h:]))) for h in range(H))
    excess = _realized_excess_by_lead(fc, values)
    assert np.all(excess <= STAKE * worst_p + 1e-9), excess
    # not vacuous: the candidate was used before it turned, and without the budget (the
    # validated pick used as it is) the same run loses more than the stake at some lead
    assert "traitor" in {c for row in f.choices()[:turn] for c in row}

    class Unbounded(AutoForecaster):
        def _allowed(self, v: str, n: int, h: int) -> tuple[float, str]:
            return float("inf"), "unbounded"

    u = Unbounded([PersistenceForecaster(), _Traitor("traitor", values, turn, seed)],
                  horizon_steps=H)
    assert np.any(_realized_excess_by_lead(_run(u, values, _calendar(n)), values)
                  > STAKE * worst_p)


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
    _run(f, values, _calendar(n))
    settled = f.min_pairs + H + 1
    assert {c for row in f.choices()[settled:] for c in row if c} == {"persistence"}
    # the same candidate with twice the margin's advantage is taken
    class Better(Close):
        def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
            b = _Told.forecast(self, past, horizon_steps)
            off = (1 - 2 * MARGIN) * (np.arange(b.pv_kw.shape[0]) + 1.0)
            return ForecastBlock(b.pv_kw + off, b.pv_kw + off, b.pv_kw + off)

    f = AutoForecaster([PersistenceForecaster(), Better("better", values, 0.0)],
                       horizon_steps=H)
    _run(f, values, _calendar(n))
    assert f.choices()[n - H][0] == "better"
    assert f.choices()[n - 1][0] == "better"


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
    _run(f, values, _calendar(n))
    ch = f.choices()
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
        runs.append((_run(f, actual, _calendar(n)), f.choices()))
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
    assert f.choices()[0][0] == "good"  # the replayed history is evidence already


def test_the_manifest_says_what_was_chosen_per_lead_and_why_and_the_shares():
    n = 48
    values = _ramp(n)
    f = AutoForecaster([PersistenceForecaster(), _Told("good", values, 0.5)],
                       horizon_steps=H)
    _run(f, values, _calendar(n))
    d = f.describe()
    assert d["name"] == "auto" and d["oracle"] is False
    assert d["candidates"] == ["persistence", "good"]
    assert (d["window_h"], d["margin"], d["min_pairs"]) == (WINDOW_H, MARGIN, f.min_pairs)
    pv = d["selection"]["pv_kw"]
    rows = pv["latest_choice"]
    assert [r["lead_steps"] for r in rows] == list(range(H))
    for r in rows:
        # at the last step with lead h: the good candidate, 0.5 kW against h + 1 kW
        assert r["chosen"] == "good"
        assert r["validation_mae"] == pytest.approx(0.5)
        assert r["persistence_validation_mae"] == pytest.approx(r["lead_steps"] + 1.0)
        assert r["scored_pairs"] == f.min_pairs
        assert "below persistence" in r["why"]
        assert r["budget"] == "realized gain" and r["realized_gain"] > 0
        assert r["allowed_deviation"] > 0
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


# -- measured cloudy cases -------------------------------------------------------------------

def _lead_errors(name: str, p: Profile, history_days: int = 0) -> list[dict[str, Any]]:
    """Error per lead of ``name`` forecasting every run step from the past only."""
    spd = round(24 / p.t_step_h)
    n_hist = history_days * spd
    cal = StepCalendar.of(p.timestamp, p.t_step_h, n_hist)
    f = build_forecaster(name, actual_pv_kw=p.pv_kw, actual_temp_outdoor_c=p.temp_outdoor_c,
                         actual_ghi_w_m2=p.ghi_w_m2, horizon_steps=H)
    f.start(cal)
    fc = np.full((p.steps - n_hist, H), np.nan)
    for g in range(n_hist, p.steps):
        h = min(H, p.steps - g)
        fc[g - n_hist, :h] = f.forecast(PastData(
            p.pv_kw[:g].copy(), p.temp_outdoor_c[:g].copy(), p.ghi_w_m2[:g].copy(), 23.0),
            h).pv_kw
    pers = np.concatenate([[np.nan] if n_hist == 0 else p.pv_kw[n_hist - 1:n_hist],
                           p.pv_kw[n_hist:-1]])
    return forecast_error_by_lead(fc, p.pv_kw[n_hist:], pers, float(p.pv_kw.max()))


def _skill_by_lead(name: str, p: Profile, history_days: int = 0) -> list[float]:
    """Skill per lead of ``name`` forecasting every run step from the past only."""
    return [float(e["skill"]) for e in _lead_errors(name, p, history_days)]


def _auto_within_its_stake(p: Profile) -> list[float]:
    """auto's skill per lead, after checking the rule of docs/forecasts.md: its summed
    absolute error exceeds persistence's by at most the one stake (STAKE x persistence's
    window MAE, at most STAKE x persistence's largest error), at every lead."""
    pers = p.pv_kw[:-1]
    worst_p = max(float(np.max(np.abs(pers[: p.steps - 1 - h] - p.pv_kw[1 + h:])))
                  for h in range(H))
    skill = []
    for e in _lead_errors("auto", p):
        excess_kw = e["n"] * (e["mae_kw"] - e["mae_persistence_kw"])
        assert excess_kw <= STAKE * worst_p + 1e-9, (e, worst_p)
        skill.append(float(e["skill"]))
    return skill


def _case(site: str, pv: str, start: str, days: int, t_step_min: int) -> Profile:
    return measured_profile(weather_site=site, pv_source=pv, start=start, days=days,
                            t_step_min=t_step_min, n_buildings=100).profile


#: The tuning case (window, margin and z were chosen on it alone): NREL SERF in Golden
#: CO, measured PV, September 11-13 2016, 15-min steps, 3 days, no history;
#: clear-sky persistence loses to persistence there at leads 0-4.
TUNING = ("golden", "serf_east", "09-11", 3, 15)


def test_on_the_tuning_case_clear_sky_persistence_loses_and_auto_keeps_its_bound():
    cs = _skill_by_lead("clearsky-persistence", _case(*TUNING))
    assert min(cs) < -0.1  # the case is one where always choosing clear sky is wrong
    _auto_within_its_stake(_case(*TUNING))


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
#: a 5 kW loss). Over 43 windows (listed in docs/forecasts.md) the lowest skill at any
#: lead was -0.0001 (hourly SERF 07-14, inside its stake), the mean +0.0002 to +0.0007 per
#: lead.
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
def test_auto_keeps_its_bound_at_every_lead_on_unseen_cloudy_cases(case):
    p = _case(*case)
    assert min(_skill_by_lead("clearsky-persistence", p)) < 0.0
    _auto_within_its_stake(p)


@pytest.mark.parametrize("case", UNSEEN_MORE, ids=lambda c: "-".join(map(str, c)))
def test_auto_keeps_its_bound_on_ten_minute_steps_other_sites_and_the_old_losses(case):
    _auto_within_its_stake(_case(*case))


@pytest.mark.parametrize("case", [("golden", "serf_east", "09-08", 1, 15),
                                  ("sand_point", "pvlib_model", "12-01", 1, 10),
                                  ("miami", "pvlib_model", "03-15", 2, 60),
                                  ("golden", "serf_east", "07-14", 3, 60)],
                         ids=lambda c: "-".join(map(str, c)))
def test_auto_on_short_profiles_and_hourly_steps_without_history_is_no_worse(case):
    # one day: nothing but persistence (no candidate differs before a day is known)
    skill = _auto_within_its_stake(_case(*case))
    if case[3] == 1:
        assert skill == [0.0] * H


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
