"""``auto``: per lead, the candidate forecaster that did best on the run's own past,
never worse than persistence.

At the start of step n (global index) every candidate (persistence, day-persistence,
clearsky-persistence, ml once it has fitted a model, and the uploaded forecasts when the
profile has them) issues its forecast of steps n .. n + H - 1. Each variable (pv_kw,
temp_outdoor_c, ghi_w_m2) at each lead h is then taken from one candidate by
rolling-origin validation on the past only; persistence unless a candidate has earned
its place:

* scoring (strictly causal): the forecast issued at origin o for target o + h is scored
  once the target's actual is known, i.e. at origins > o + h; nothing issued at or after
  n and no actual of a step >= n enters. Each candidate's absolute error and
  persistence's on the same pair go into running sums (one pair per candidate, variable
  and lead per step; nothing is forecast twice).
* evidence: only informative pairs count (the actual or either forecast non-zero: at
  night every forecaster says 0 and is right). The window holds the informative pairs
  whose target lies in the last ``window_h`` hours (at least ``window_min_steps`` steps);
  a candidate is eligible at lead h only when the whole window is informative
  (``min_pairs`` = the window's steps: a full window of daylight).
* the rule: an eligible candidate is picked if its window MAE is below (1 - ``margin``)
  times persistence's on the same pairs, its mean paired difference lies ``z`` standard
  errors below 0, and its MAE over every pair scored so far is below persistence's;
  among several, the lowest MAE ratio.
* validation: the rule's own picks are scored like a candidate; at lead h they are
  validated while their summed gain over persistence (sum of |e_persistence| - |e_rule|
  over every scored pair) exceeds ``gain_z`` times the root sum of squares of the paired
  gains. Otherwise (too little evidence, a tie, a loss) persistence.
* the night rule (pv_kw and ghi_w_m2, only where the PV's location is known): a target
  step during which the sun stays more than 6 degrees below the horizon (the public-
  instant rule of the privacy release, :func:`dpflex.core.public_instants.public_instants`:
  pvlib solar position at the step's instants, public geometry known ahead) is forecast
  0. Neither PV nor GHI can be positive then: for an actual y <= 0 and persistence's
  p >= 0, |p - y| - |0 - y| = p, a gain over persistence that is certain (and 0 is no
  worse than any forecast >= 0). Its premise is checked on the run's own past: from the
  origin after a night actual > 0 was measured (a meter offset, a wrong location,
  smoothed data) the rule is off for that variable, and the manifest says when and why.
* the budget: a validated pick moves the forecast used at lead h away from persistence
  by no more than the *realized* gain at that lead (sum of |e_persistence| - |e_used|
  over the scored forecasts actually used, night forecasts included) less the worst case
  of the used forecasts not scored yet (|used - persistence| each, since |e_used| -
  |e_persistence| <= |used - persistence| whatever the actual; a pending night forecast
  counts 0 while the rule is on: its gain is certain), less a rounding guard of 1e-9 of
  persistence's summed error there. pv_kw and ghi_w_m2 have no other seed: the first move
  is paid by a realized night gain, none before it.

What is guaranteed, at every lead h < ``horizon_steps`` and whatever the data (against
persistence as the candidate forecasts it: the last value, clipped at 0 for PV and GHI):

* pv_kw, ghi_w_m2 with a location, while every night actual is <= 0: summed |e_auto| <=
  summed |e_persistence|, i.e. skill >= 0 exactly. At the last move o* from persistence
  (other than by the night rule) its size d <= G - P (realized gain less pending worst
  case); afterwards the pending forecasts lose at most P, the move at most d, and every
  later forecast is persistence's or a night 0 (gain >= 0), so the final gain is >= 0.
* pv_kw, ghi_w_m2 after the rule switched itself off: the excess is at most the sum of
  min(persistence, actual) over the night forecasts whose actual was > 0 (their loss
  |y| - |p - y| is at most that); they were all issued before the switch, at most h + 1
  of them at lead h. The manifest gives the bound per lead.
* pv_kw, ghi_w_m2 without a location: persistence exactly (skill 0): nothing certain
  funds a move. This is the honest choice: any seed that is not certain can be lost.
* temp_outdoor_c has no certain gain: before anything has been used at a lead it may
  move, once, by a stake of ``stake`` times persistence's window MAE; so its summed
  absolute error exceeds persistence's by at most that one stake: skill >= -stake /
  (persistence's summed error), and < 0 only if the stake was lost.

The settings were tuned on one case (NREL SERF, measured PV, 2016-09-11 to 09-13, 15-min
steps, no history) and a development set, and checked on cases neither saw
(tests/core/test_forecast_selection.py). With a history before the run its last
``REPLAY_DAYS`` are replayed once at the first step (each candidate forecasting from the
past before each origin), so validation evidence exists from the run's first step (the
replay neither spends nor banks a realized gain: nothing replayed is used; the night
rule's premise is checked on the whole history); without one, the run's first day is
persistence and the night rule.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
import numpy.typing as npt

from ..public_instants import DEFAULT_SUN_BELOW_DEG, public_instants
from .base import ForecastBlock, Forecaster, PastData, StepCalendar
from .clearsky import SiteLocation

FloatArray = npt.NDArray[np.float64]

VARIABLES = ("pv_kw", "temp_outdoor_c", "ghi_w_m2")
#: The variables that cannot be positive while the sun is well below the horizon.
NIGHT_VARIABLES = ("pv_kw", "ghi_w_m2")
PERSISTENCE = "persistence"
#: What the manifest calls a forecast set to 0 by the night rule.
NIGHT = "night-zero"
#: The window: pairs whose target lies in the last this many hours before t_n [h] ...
WINDOW_H = 12.0
#: ... but at least this many steps (at 60-min steps: 6 h) [steps]. A candidate needs
#: the whole window informative (one pair per step of the window, all in daylight).
WINDOW_MIN_STEPS = 6
#: At the first step, origins of the history replayed to fill the window [d].
REPLAY_DAYS = 2
#: A candidate must beat persistence's window MAE by this share [-].
MARGIN = 0.2
#: ... and its paired mean error difference must lie this many standard errors below 0.
Z = 1.0
#: The rule's picks are validated at a lead once their summed gain over persistence
#: exceeds this many times the root sum of squares of the paired gains [-].
GAIN_Z = 1.0
#: temp_outdoor_c only (it has no certain gain): the one stake per lead: before any
#: realized gain, the forecast used may move from persistence by this share of
#: persistence's window MAE, once [-]. pv_kw and ghi_w_m2 have no stake.
STAKE = 0.01
#: Rounding guard: a move is allowed only up to the budget less this share of
#: persistence's summed error over the scored forecasts used at that lead [-].
ROUNDING = 1e-9


class _Scores:
    """Scored pairs of one candidate and one variable: the forecasts it issued, and per
    lead the informative pairs of the window (target, its error, persistence's on the
    same pair) with their running sums."""

    def __init__(self, steps: int, horizon: int) -> None:
        self.issued = np.full((steps, horizon), np.nan)  # forecast issued at o for o + h
        self.pairs: list[deque[tuple[int, float, float]]] = [deque() for _ in range(horizon)]
        self.sum_c = np.zeros(horizon)
        self.sum_p = np.zeros(horizon)
        self.sum_d2 = np.zeros(horizon)  # squared paired differences (err_c - err_p)^2
        self.total_c = np.zeros(horizon)  # every informative pair scored so far
        self.total_p = np.zeros(horizon)

    def add(self, h: int, target: int, err_c: float, err_p: float) -> None:
        self.pairs[h].append((target, err_c, err_p))
        self.sum_c[h] += err_c
        self.sum_p[h] += err_p
        self.sum_d2[h] += (err_c - err_p) ** 2
        self.total_c[h] += err_c
        self.total_p[h] += err_p

    def expire(self, first_target: int) -> None:
        """Drop the pairs whose target is before ``first_target``."""
        for h, q in enumerate(self.pairs):
            while q and q[0][0] < first_target:
                _, old_c, old_p = q.popleft()
                self.sum_c[h] -= old_c
                self.sum_p[h] -= old_p
                self.sum_d2[h] -= (old_c - old_p) ** 2
            if not q:  # no rounding residue once the window is empty
                self.sum_c[h] = self.sum_p[h] = self.sum_d2[h] = 0.0


class AutoForecaster:
    """Per variable and lead, the candidate with the best rolling-origin validation on the
    run's own past; persistence while the evidence is short (module docstring)."""

    name = "auto"
    oracle = False

    def __init__(  # noqa: PLR0913  the candidates, the rule's settings and the location
            self, candidates: Sequence[Forecaster], *, window_h: float = WINDOW_H,
            window_min_steps: int = WINDOW_MIN_STEPS, margin: float = MARGIN,
            z: float = Z, gain_z: float = GAIN_Z, stake: float = STAKE,
            horizon_steps: int = 6, location: SiteLocation | None = None) -> None:
        names = [c.name for c in candidates]
        if PERSISTENCE not in names:
            raise ValueError("auto needs persistence among its candidates")
        if any(c.oracle for c in candidates):
            raise ValueError("auto never chooses an oracle")
        self.candidates = list(candidates)
        self.names = names
        self.window_h = float(window_h)
        self.window_min_steps = int(window_min_steps)
        self.margin = float(margin)
        self.z = float(z)
        self.gain_z = float(gain_z)
        self.stake = float(stake)  # temp_outdoor_c only
        self.horizon_steps = max(1, int(horizon_steps))
        self.location = location
        self.min_pairs = self.window_min_steps  # set from the calendar by start()

    def start(self, calendar: StepCalendar) -> None:
        self._calendar = calendar
        for c in self.candidates:
            c.start(calendar)
        self._window = max(self.window_min_steps, round(self.window_h / calendar.t_step_h))
        self.min_pairs = self._window
        h = self.horizon_steps
        self._scores = {(c, v): _Scores(calendar.steps, h) for c in self.names
                        for v in VARIABLES}
        self._next = 0  # the next origin to issue (every origin before it is issued)
        self._choices = {v: np.full((calendar.steps, h), -1, dtype=np.int64)
                         for v in VARIABLES}
        self._last: dict[str, dict[int, dict[str, Any]]] = {v: {} for v in VARIABLES}
        # what the rule said at each origin and lead, and its cumulative gain over
        # persistence (sum of |e_persistence| - |e_rule| over the scored pairs) per lead
        self._rule_issued = {v: np.full((calendar.steps, h), np.nan) for v in VARIABLES}
        self._rule_gain = {v: np.zeros(h) for v in VARIABLES}
        self._out_issued = {v: np.full((calendar.steps, h), np.nan) for v in VARIABLES}
        self._out_gain = {v: np.zeros(h) for v in VARIABLES}
        self._rule_gain2 = {v: np.zeros(h) for v in VARIABLES}
        self._out_abs_p = {v: np.zeros(h) for v in VARIABLES}  # sum |e_p|, scored used
        self._staked = {v: np.zeros(h, dtype=bool) for v in VARIABLES}
        # the night rule: steps with the sun more than DEFAULT_SUN_BELOW_DEG below the
        # horizon over the whole step (public geometry, known ahead), where the location
        # is known; per variable on until a night actual > 0 is measured
        self._night = night_steps(calendar, self.location)
        self._night_on = dict.fromkeys(NIGHT_VARIABLES, self.location is not None)
        self._night_off: dict[str, dict[str, Any]] = {}
        self._checked = 0  # actuals of steps before this one were checked
        self._night_used = {v: np.zeros((calendar.steps, h), dtype=bool)
                            for v in NIGHT_VARIABLES}
        self._night_gain = {v: np.zeros(h) for v in NIGHT_VARIABLES}
        # sum of min(persistence, actual) over night forecasts whose actual was > 0
        self._night_risk = {v: np.zeros(h) for v in NIGHT_VARIABLES}

    # -- candidates and scoring ----------------------------------------------------------
    def _valid(self, c: Forecaster) -> bool:
        """Whether a candidate's forecasts are its own yet (ml: once a model is fitted)."""
        return c.name != "ml" or bool(getattr(c, "trainings", None))

    def _issue(self, past: PastData, n: int, horizon: int) -> dict[str, ForecastBlock]:
        """Every candidate's forecast from origin n (past[:n]), stored for scoring."""
        sub = past if past.n == n else PastData(
            past.pv_kw[:n].copy(), past.temp_outdoor_c[:n].copy(), past.ghi_w_m2[:n].copy(),
            past.fallback_temp_outdoor_c)
        self._score(sub)
        blocks = {}
        h_store = min(horizon, self.horizon_steps)
        for c in self.candidates:
            block = c.forecast(sub, horizon)
            blocks[c.name] = block
            if not self._valid(c):
                continue
            for v in VARIABLES:
                values = getattr(block, v)[:h_store]
                self._scores[(c.name, v)].issued[n, : values.shape[0]] = values
        return blocks

    def _score(self, past: PastData) -> None:
        """Score the pairs whose target is step n - 1, known from origin n on."""
        n = past.n
        if n == 0:
            return
        t = n - 1
        for v in VARIABLES:
            actual = float(getattr(past, v)[t])
            p = self._scores[(PERSISTENCE, v)]
            for h in range(min(self.horizon_steps, n)):
                o = t - h
                pf = p.issued[o, h]
                if np.isnan(pf):
                    continue
                rf = self._rule_issued[v][o, h]
                if not np.isnan(rf):
                    self._rule_gain[v][h] += abs(pf - actual) - abs(rf - actual)
                    self._rule_gain2[v][h] += (abs(pf - actual) - abs(rf - actual)) ** 2
                of = self._out_issued[v][o, h]
                if not np.isnan(of):
                    self._out_gain[v][h] += abs(pf - actual) - abs(of - actual)
                    self._out_abs_p[v][h] += abs(pf - actual)
                    if v in self._night_used and self._night_used[v][o, h]:
                        self._night_gain[v][h] += abs(pf - actual) - abs(of - actual)
                        if actual > 0.0:
                            self._night_risk[v][h] += min(pf, actual)
                for c in self.names:
                    s = self._scores[(c, v)]
                    f = s.issued[o, h]
                    # night pairs (all zero, every forecaster right) are no evidence
                    if np.isnan(f) or (actual == 0.0 and f == 0.0 and pf == 0.0):
                        continue
                    s.add(h, t, abs(f - actual), abs(pf - actual))
            for c in self.names:
                self._scores[(c, v)].expire(n - self._window)

    def _choose(self, v: str, h: int) -> tuple[int, list[dict[str, Any]]]:
        """Index of the candidate for variable v at lead h, and the evidence."""
        best, best_ratio = self.names.index(PERSISTENCE), 1.0 - self.margin
        table = []
        for i, c in enumerate(self.names):
            s = self._scores[(c, v)]
            pairs = len(s.pairs[h])
            mae_c = s.sum_c[h] / pairs if pairs else None
            mae_p = s.sum_p[h] / pairs if pairs else None
            table.append({"candidate": c, "scored_pairs": pairs, "mae": mae_c,
                          "mae_persistence_same_pairs": mae_p})
            if c == PERSISTENCE or pairs < self.min_pairs or not s.sum_p[h] > 0:
                continue
            ratio = s.sum_c[h] / s.sum_p[h]
            # the paired mean difference must also lie below 0 by z standard errors
            mean_d = (s.sum_c[h] - s.sum_p[h]) / pairs
            var_d = max(s.sum_d2[h] / pairs - mean_d**2, 0.0) * pairs / max(pairs - 1, 1)
            if mean_d + self.z * np.sqrt(var_d / pairs) >= 0.0:
                continue
            # and over every pair scored so far (the run's whole past) it beats persistence
            if not s.total_c[h] < s.total_p[h]:
                continue
            if ratio < best_ratio:
                best, best_ratio = i, ratio
        return best, table

    # -- the forecaster ------------------------------------------------------------------
    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        n = past.n
        # origins not issued yet (the history before the run's first step): replay the
        # last REPLAY_DAYS of them so the first step already has evidence
        replay = REPLAY_DAYS * self._calendar.steps_per_day
        for o in range(max(self._next, n - replay), n):
            self._step(past, o, min(self.horizon_steps, self._calendar.steps - o))
        self._next = n + 1
        return self._step(past, n, horizon_steps)

    def _step(self, past: PastData, n: int, horizon_steps: int) -> ForecastBlock:
        """Issue every candidate at origin n, apply the rule, and keep what it said."""
        self._check_night(past, n)
        blocks = self._issue(past, n, horizon_steps)
        out = {v: np.asarray(getattr(blocks[PERSISTENCE], v), dtype=np.float64).copy()
               for v in VARIABLES}
        for v in VARIABLES:
            for h in range(out[v].shape[0]):
                self._decide(v, n, h, blocks, out[v])
        return ForecastBlock(out["pv_kw"], out["temp_outdoor_c"], out["ghi_w_m2"])

    def _decide(self, v: str, n: int, h: int, blocks: dict[str, ForecastBlock],
                out: FloatArray) -> None:
        """The forecast used for variable v at (n, h): persistence's (``out[h]`` on entry),
        0 by the night rule, or moved toward the rule's pick within the budget."""
        p_index = self.names.index(PERSISTENCE)
        lead = min(h, self.horizon_steps - 1)
        i, table = self._choose(v, lead)
        values = getattr(blocks[self.names[i]], v)
        rule = float(values[h]) if h < values.shape[0] else float(out[h])
        scored_lead = h < self.horizon_steps
        if scored_lead:
            self._rule_issued[v][n, h] = rule
        pers = float(out[h])
        acted, allowed, budget = p_index, 0.0, "not validated"
        # beyond the scored leads nothing is validated: persistence; replayed history
        # origins (before the run) are validation only: what they would have used is never
        # used, so it neither spends nor banks
        in_run = n >= self._calendar.n_history
        if in_run and scored_lead and self._night_applies(v, n + h):
            # the target step is night: 0, which gains |persistence| over persistence
            # whatever the actual <= 0 (and is no worse than any forecast >= 0)
            out[h] = 0.0
            allowed, budget = abs(pers), "night"  # the move made: certain to gain it
            if pers != 0.0:  # a move from persistence (else persistence's own value)
                acted = len(self.names)
            self._night_used[v][n, h] = True
        elif in_run and scored_lead and i != p_index and self._validated(v, h):
            allowed, budget = self._allowed(v, n, h)
            moved = float(np.clip(rule - pers, -allowed, allowed))
            if moved != 0.0:
                out[h] = pers + moved
                acted = i
                if budget == "stake":
                    self._staked[v][h] = True
        if in_run and scored_lead:
            self._out_issued[v][n, h] = out[h]
        if scored_lead and n < self._calendar.steps:
            self._choices[v][n, h] = acted
        self._last[v][h] = {
            "lead_steps": h, "at_run_step": n - self._calendar.n_history,
            "chosen": self._label(acted), "rule_choice": self.names[i],
            "rule_gain": float(self._rule_gain[v][lead]),
            "realized_gain": float(self._out_gain[v][lead]),
            "allowed_deviation": allowed, "budget": budget,
            "used_value": float(out[h]), "rule_value": rule,
            "persistence_value": pers, "candidates": table}

    def _label(self, index: int) -> str:
        return NIGHT if index == len(self.names) else self.names[index]

    # -- the night rule ------------------------------------------------------------------
    def _night_applies(self, v: str, target: int) -> bool:
        return (v in self._night_on and self._night_on[v] and target < self._night.shape[0]
                and bool(self._night[target]))

    def _check_night(self, past: PastData, n: int) -> None:
        """The night rule's premise on the measured past (steps before n only): a night
        actual > 0 (a meter offset, a misplaced location, smoothed data) turns the rule
        off for that variable from origin n on."""
        for t in range(self._checked, min(n, self._night.shape[0])):
            if not self._night[t]:
                continue
            for v in NIGHT_VARIABLES:
                actual = float(getattr(past, v)[t])
                if self._night_on[v] and actual > 0.0:
                    self._night_on[v] = False
                    self._night_off[v] = {
                        "at_run_step": t - self._calendar.n_history,
                        "off_from_run_step": n - self._calendar.n_history,
                        "actual": actual}
        self._checked = max(self._checked, n)

    def _pending_exposure(self, v: str, n: int, h: int) -> float:
        """Worst-case loss of the forecasts used at lead h not scored yet (issued at
        n - h .. n - 1): sum of |used - persistence| [unit of v] (|e_used| - |e_p| is at
        most |used - persistence| whatever the actual)."""
        lo = max(0, n - h)
        used = self._out_issued[v][lo:n, h]
        pers = self._scores[(PERSISTENCE, v)].issued[lo:n, h]
        ok = ~np.isnan(used) & ~np.isnan(pers)
        if v in self._night_on and self._night_on[v]:
            # a night forecast (0) gains |persistence| whatever the actual <= 0: no risk
            ok &= ~self._night_used[v][lo:n, h]
        return float(np.sum(np.abs(used[ok] - pers[ok])))

    def _allowed(self, v: str, n: int, h: int) -> tuple[float, str]:
        """How far the forecast used at (n, h) may move from persistence [unit of v], and
        which budget allows it: the realized gain left after the worst case of every
        pending forecast, or the one stake while nothing has been used yet."""
        gain = float(self._out_gain[v][h])
        pending = self._pending_exposure(v, n, h)
        if gain > 0.0:
            guard = ROUNDING * float(self._out_abs_p[v][h])
            return max(gain - pending - guard, 0.0), "realized gain"
        if v in NIGHT_VARIABLES:  # no stake: nothing to move with before a certain gain
            return 0.0, "no gain yet" if gain == 0.0 else "realized loss"
        if gain == 0.0 and pending == 0.0 and not self._staked[v][h]:
            s = self._scores[(PERSISTENCE, v)]
            pairs = len(s.pairs[h])
            return self.stake * (s.sum_p[h] / pairs if pairs else 0.0), "stake"
        if gain < 0.0:
            return 0.0, "realized loss"
        return 0.0, "stake pending" if pending > 0.0 else "stake spent"

    def _validated(self, v: str, h: int) -> bool:
        """The rule's picks at lead h gained over persistence on the scored past, by more
        than ``gain_z`` times the root sum of squares of the paired gains."""
        gain = self._rule_gain[v][h]
        return bool(gain > 0.0 and gain > self.gain_z * np.sqrt(self._rule_gain2[v][h]))

    def choices(self, variable: str = "pv_kw") -> list[list[str | None]]:
        """The candidate chosen at each run step (rows) and lead (columns)."""
        n0 = self._calendar.n_history
        ch = self._choices[variable][n0:]
        return [[self._label(int(i)) if i >= 0 else None for i in row] for row in ch]

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name, "oracle": False,
            "candidates": list(self.names),
            "window_h": self.window_h, "window_min_steps": self.window_min_steps,
            "window_steps": getattr(self, "_window", None),
            "min_pairs": getattr(self, "min_pairs", None), "z": self.z,
            "margin": self.margin, "history_replayed_days": REPLAY_DAYS,
            "gain_z": self.gain_z, "stake_temp_outdoor_c": self.stake,
            "method": self._method(),
            "night_rule": self._night_record(),
            "guarantee": {v: self._guarantee(v) for v in VARIABLES},
        }
        if not hasattr(self, "_calendar"):
            return out
        out["selection"] = {v: self._selection(v) for v in VARIABLES}
        out["unit"] = {"pv_kw": "kW", "temp_outdoor_c": "°C", "ghi_w_m2": "W/m2"}
        out["candidate_settings"] = {c.name: c.describe() for c in self.candidates
                                     if c.name != PERSISTENCE}
        return out

    def _method(self) -> str:
        return (
            "per variable and lead, at every step: the candidate whose MAE over the "
            f"informative (origin, lead) pairs with targets in the last {self.window_h:g} h "
            f"(at least {self.window_min_steps} steps; a whole window of them needed) is "
            f"below persistence's on the same pairs by more than {self.margin:g}, whose mean "
            f"paired difference lies {self.z:g} standard errors below 0 and whose MAE over "
            "all scored pairs is below persistence's (the lowest ratio wins). The rule's "
            "pick is used only while its picks have gained over persistence at that lead by "
            f"more than {self.gain_z:g} root sum of squares of the paired gains, and then "
            "moves the forecast from persistence by no more than the realized gain of the "
            "forecasts used at that lead, less the worst case of those not scored yet; "
            "persistence otherwise. pv_kw and ghi_w_m2: where the PV's location is known, "
            "a target step with the sun more than "
            f"{DEFAULT_SUN_BELOW_DEG:g} degrees below the horizon over the whole step is "
            "forecast 0 (night rule), whose gain over persistence is certain while night "
            "actuals are <= 0: it is what first funds a move; no stake. temp_outdoor_c: "
            f"once, before any gain, a stake of {self.stake:g} persistence's window MAE. "
            "Pairs are scored only once their target is measured; with a history its last "
            f"{REPLAY_DAYS} days are replayed first (validation only).")

    def _night_record(self) -> dict[str, Any]:
        loc = self.location
        out: dict[str, Any] = {
            "location": None if loc is None else {"latitude": loc.latitude_deg,
                                                  "longitude": loc.longitude_deg},
            "sun_below_deg": DEFAULT_SUN_BELOW_DEG,
            "rule": "pv_kw and ghi_w_m2 of a target step during which the sun (pvlib solar "
            "position, apparent elevation, the public-instant rule of the privacy release) "
            f"stays more than {DEFAULT_SUN_BELOW_DEG:g} degrees below the horizon are "
            "forecast 0; the rule is off for a variable from the step after a night actual "
            "> 0 was measured, and off altogether without a location",
        }
        if not hasattr(self, "_calendar"):
            return out
        n0 = self._calendar.n_history
        out["night_steps_in_run"] = int(np.count_nonzero(self._night[n0:]))
        out["status"] = {v: ("no location" if loc is None
                             else "on" if self._night_on[v] else "switched off")
                         for v in NIGHT_VARIABLES}
        out["switched_off"] = {v: self._night_off[v] for v in NIGHT_VARIABLES
                               if v in self._night_off}
        out["realized_night_gain_by_lead"] = {v: [float(g) for g in self._night_gain[v]]
                                              for v in NIGHT_VARIABLES}
        out["night_loss_bound_by_lead"] = {v: [float(b) for b in self._night_risk[v]]
                                           for v in NIGHT_VARIABLES}
        return out

    def _guarantee(self, v: str) -> str:
        """What is guaranteed for variable v, in words (module docstring)."""
        if v not in NIGHT_VARIABLES:
            return ("at every lead the summed absolute error exceeds persistence's by at "
                    f"most one stake ({self.stake:g} x persistence's window MAE at that "
                    "lead): skill >= -stake x MAE_window / sum |e_persistence|, < 0 only if "
                    "the stake was lost")
        if self.location is None:
            return ("persistence exactly: without the PV's location there is no night rule, "
                    "so no certain gain to fund a move (skill 0 at every lead)")
        if not hasattr(self, "_calendar") or self._night_on[v]:
            return ("skill >= 0 exactly at every lead: the summed absolute error is at most "
                    "persistence's, since every move from persistence is funded by realized "
                    "gains, first of all the night rule's, certain while night actuals are "
                    "<= 0 (every night actual measured in this run was)")
        off = self._night_off[v]
        return (f"the night rule was switched off from run step {off['off_from_run_step']} "
                f"(a night actual of {off['actual']:.4g} > 0 at run step "
                f"{off['at_run_step']}): at lead h the summed absolute error exceeds "
                "persistence's by at most the sum of min(persistence, actual) over the "
                "night forecasts whose actual was > 0 (at most h + 1, all issued before "
                "the switch; night_loss_bound_by_lead)")

    def _selection(self, v: str) -> dict[str, Any]:
        n0 = self._calendar.n_history
        ch = self._choices[v][n0:]
        labels = [*self.names, NIGHT] if v in NIGHT_VARIABLES else list(self.names)
        issued = ch[ch >= 0]
        share = {c: (float(np.mean(issued == i)) if issued.size else 0.0)
                 for i, c in enumerate(labels)}
        by_lead = []
        for h in range(ch.shape[1]):
            col = ch[:, h][ch[:, h] >= 0]
            by_lead.append({c: (float(np.mean(col == i)) if col.size else 0.0)
                            for i, c in enumerate(labels)})
        final = []
        for _, row in sorted(self._last[v].items()):
            table = row["candidates"]
            pers = next(t for t in table if t["candidate"] == PERSISTENCE)
            chosen = next((t for t in table if t["candidate"] == row["chosen"]), pers)
            final.append({
                "lead_steps": row["lead_steps"], "at_run_step": row["at_run_step"],
                "chosen": row["chosen"],
                "validation_mae": chosen["mae"],
                "persistence_validation_mae": chosen["mae_persistence_same_pairs"],
                "scored_pairs": chosen["scored_pairs"],
                "persistence_scored_pairs": pers["scored_pairs"],
                "rule_choice": row["rule_choice"],
                "rule_gain": row["rule_gain"],
                "realized_gain": row["realized_gain"],
                "allowed_deviation": row["allowed_deviation"],
                "budget": row["budget"],
                "why": _why(row, chosen, self.min_pairs, self.margin),
                "candidates": table,
            })
        return {"share_of_steps": share, "share_of_steps_by_lead": by_lead,
                "latest_choice": final}


def night_steps(calendar: StepCalendar, location: SiteLocation | None) -> npt.NDArray[np.bool_]:
    """Per global step: the sun stays more than DEFAULT_SUN_BELOW_DEG below the horizon
    over the whole step at ``location`` (:func:`dpflex.core.public_instants.public_instants`,
    public geometry only); all False without a location."""
    if location is None or calendar.steps == 0:
        return np.zeros(calendar.steps, dtype=np.bool_)
    starts = [datetime.fromtimestamp(float(t), UTC) for t in calendar.t_s]
    return public_instants(starts, location.latitude_deg, location.longitude_deg,
                           t_step_h=calendar.t_step_h)


def _why(row: dict[str, Any], chosen: dict[str, Any], min_pairs: int, margin: float) -> str:
    gain = f"{row['rule_gain']:.4g}"
    realized = f"{row['realized_gain']:.4g}"
    if row["budget"] == "night" and row["chosen"] != NIGHT:
        return ("persistence (0 already): the target step is night (the sun more than "
                f"{DEFAULT_SUN_BELOW_DEG:g} degrees below the horizon over the whole step)")
    if row["chosen"] == NIGHT:
        return (f"0: the target step is night (the sun more than {DEFAULT_SUN_BELOW_DEG:g} "
                "degrees below the horizon over the whole step), where persistence said "
                f"{row['persistence_value']:.4g}; a gain over persistence whatever the "
                "actual <= 0")
    if row["chosen"] != PERSISTENCE:
        return (f"validation MAE {chosen['mae']:.4g} below persistence's "
                f"{chosen['mae_persistence_same_pairs']:.4g} by more than {margin:g} on "
                f"{chosen['scored_pairs']} pairs; the rule's picks gained {gain} over "
                f"persistence; moved from persistence by at most "
                f"{row['allowed_deviation']:.4g} ({row['budget']}; realized gain {realized})")
    if row["rule_choice"] != PERSISTENCE:
        if row["budget"] == "not validated":
            return (f"persistence: the rule picks {row['rule_choice']}, but its picks have "
                    f"not gained significantly over persistence yet (gain {gain})")
        return (f"persistence: the rule picks {row['rule_choice']} (gain {gain}), but "
                f"nothing is left to risk ({row['budget']}; realized gain {realized})")
    return (f"persistence: no candidate beat it by more than {margin:g} with a full window "
            f"of {min_pairs} informative pairs")
