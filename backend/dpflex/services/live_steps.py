"""Deciding the steps of live sessions (docs/live.md, Deciding step k).

At the cut-off c_k of a running session a worker

1. **claims** step k by inserting its row (unique on session and k) with a lease; a row
   whose lease expired is taken over (attempts + 1); a step whose end passed before any
   worker could decide it is recorded ``missed`` (no commands);
2. **prepares** the decision from what was recorded at or before c_k only (every input
   is a query on ``recorded_at <= c_k``): the meter's row of step k-1 (the reference
   r_{k-1} = pv_{k-1} - n_{k-1} it releases, spending ΔQ/b at t_{k-1} on the PV source's
   ledger, public instants released as 0 for nothing), each unit's status and estimated
   temperature at t_k, and the decision of the core stepper
   (:class:`dpflex.core.live.stepper.LoopStepper`) under the deadline;
3. **commits** the decision, the release, its spend, the commands (dispatch mode) and the
   alarms in one transaction that writes only while the lease is held (a conditional
   update of the step row; otherwise everything rolls back). A release that would exceed
   the organisation's budget puts the session in ``budget_exhausted`` instead: nothing
   released, no command, no more steps.

Each worker keeps one :class:`LoopStepper` per session in memory (the forecaster, the
controller's plan, the spells, the margin); a worker that takes a session over rebuilds it
with ``LoopStepper.replay`` from the stored steps, which hold everything their decisions
were made from.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dpflex.core.compressor import CompressorDefaults, CompressorLimits, resolve_default
from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import PrivacyBudgetExceededError
from dpflex.core.fleet import Fleet
from dpflex.core.forecast import SiteLocation, build_forecaster
from dpflex.core.forecast.base import PastData, StepCalendar
from dpflex.core.ledger import WINDOW_H, Spend, check_release
from dpflex.core.live.clock import SessionClock
from dpflex.core.live.commands import command_id, command_window
from dpflex.core.live.estimate import UnitStatus, classify, estimate_temperatures_c
from dpflex.core.live.stepper import LoopStepper, StepOutcome
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.storage import accounts as account_repo
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import live_sessions as repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import releases as release_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import (
    LiveSessionRow,
    LiveSessionStatus,
    LiveStepRow,
    LiveStepStatus,
    OrganisationRow,
)
from dpflex.storage.records import CONTROL, PRIVACY

from .compressor_defaults import defaults_of
from .live_sessions import session_clock

log = logging.getLogger(__name__)

DEFAULT_LEASE_S = 30.0
"""How long a claimed step belongs to its worker [s wall] (longer than any deadline)."""

FRESH, STALE, OFFLINE = 0, 1, 2
_CODE = {UnitStatus.FRESH.value: FRESH, UnitStatus.STALE.value: STALE,
         UnitStatus.OFFLINE.value: OFFLINE}

Clock = Callable[[], datetime]


class LeaseLostError(RuntimeError):
    """The worker no longer holds the step's lease: its decision was not written."""


# --- the session as the steps need it ---------------------------------------------------


@dataclass(frozen=True, eq=False)
class SessionContext:
    """A session's settings and fleet, loaded once per step."""

    row: LiveSessionRow
    clock: SessionClock
    fleet: Fleet
    building_ids: list[str]
    noise_kw: npt.NDArray[np.float64]
    public: npt.NDArray[np.bool_]
    control: ControlSpec
    t_step_h: float
    model: DiscreteThermalModel
    location: tuple[float, float] | None
    compressor: CompressorDefaults = field(default_factory=CompressorDefaults)

    @property
    def step(self) -> timedelta:
        return timedelta(minutes=self.row.step_minutes)

    def cutoff(self, k: int) -> datetime:
        return self.clock.cutoff(k, self.row.cutoff_offset_s)


def load_context(session: Session, session_id: int) -> SessionContext | None:
    """The session's context, None when it or its fleet is gone."""
    row = repo.get_session(session=session, session_id=session_id)
    if row is None or row.fleet_id is None:
        return None
    fleet = fleet_repo.load_fleet(session=session, fleet_id=row.fleet_id)
    t_step_h = row.step_minutes / 60.0
    return SessionContext(
        row=row, clock=session_clock(row), fleet=fleet, building_ids=repo.building_ids(row),
        noise_kw=repo.noise_kw(row), public=repo.public_steps(row),
        control=CONTROL.decode(row.control), t_step_h=t_step_h,
        model=DiscreteThermalModel.for_fleet(fleet, t_step_h),
        location=PRIVACY.decode(row.privacy).location,
        compressor=_organisation_compressor(session, row.organisation_id))


def _organisation_compressor(session: Session, organisation_id: int) -> CompressorDefaults:
    org = account_repo.get_organisation(session=session, organisation_id=organisation_id)
    return CompressorDefaults() if org is None else defaults_of(org)


def new_stepper(ctx: SessionContext) -> LoopStepper:
    """A fresh stepper of the session (step 0 next)."""
    control = ctx.control
    location = None if ctx.location is None else SiteLocation(*ctx.location)
    empty = np.zeros(0)
    forecaster = build_forecaster(control.forecast, actual_pv_kw=empty,
                                  actual_temp_outdoor_c=empty, actual_ghi_w_m2=empty,
                                  horizon_steps=control.horizon_steps, location=location)
    calendar = StepCalendar.of([ctx.clock.t(k) for k in range(ctx.row.steps)], ctx.t_step_h, 0)
    # the run path's precedence (docs/model.md, Compressor protection): the fleet's row,
    # the control's default, the organisation's, no limit
    org = ctx.compressor
    limits = CompressorLimits.resolve(
        ctx.fleet, resolve_default(control.min_on_minutes_default, org.min_on_minutes).value,
        resolve_default(control.min_off_minutes_default, org.min_off_minutes).value,
        resolve_default(None, org.max_starts_per_hour, float("inf")).value)
    return LoopStepper(ctx.fleet, ctx.t_step_h, control.build(), forecaster, calendar,
                       compressor=limits, robust_margin=control.robust_margin,
                       noise_kw=ctx.noise_kw)


# --- what step k is decided from ---------------------------------------------------------


@dataclass(frozen=True, eq=False)
class History:
    """The stored steps before k and every meter row, as read for step k."""

    rows: dict[int, LiveStepRow]
    meter: list[repo.MeterRow]

    def weather_by(self, cutoff: datetime) -> dict[int, tuple[float, float, float]]:
        """The meter rows recorded at or before ``cutoff``: k -> (pv, T_out, GHI)."""
        return {m.k: (m.pv_kw, m.temp_outdoor_c, m.ghi_w_m2) for m in self.meter
                if m.recorded_at <= cutoff}

    def forecast0(self, i: int) -> tuple[float, float, float] | None:
        """What step i's forecaster issued for step i itself (lead 0)."""
        row = self.rows.get(i)
        if row is None or not row.forecast:
            return None
        fc = row.forecast
        return float(fc["pv_kw"][0]), float(fc["temp_outdoor_c"][0]), float(fc["ghi_w_m2"][0])


def read_history(session: Session, ctx: SessionContext, k: int) -> History:
    rows = {r.k: r for r in repo.steps_of(session=session, session_id=ctx.row.id, before_k=k)}
    start = ctx.clock.t(0)
    meter = repo.meter_rows(session=session, session_id=ctx.row.id, start_at=start,
                            step=ctx.step, before_k=k)
    return History(rows, meter)


def _filled_weather(ctx: SessionContext, hist: History, k: int, cutoff: datetime
                    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """(k, 3) pv, T_out, GHI of steps 0 .. k-1 as known at ``cutoff``: the meter's row
    where recorded by then, else the forecast the step was decided on, else the last
    value known; and which were measured."""
    known = hist.weather_by(cutoff)
    out = np.empty((k, 3))
    measured = np.zeros(k, dtype=bool)
    last = (0.0, float(np.mean(ctx.fleet.temp_setpoint_c)), 0.0)
    for i in range(k):
        value = known.get(i)
        measured[i] = value is not None
        if value is None:
            value = hist.forecast0(i) or last
        out[i] = value
        last = value
    return out, measured


def past_at(ctx: SessionContext, hist: History, k: int, temp_c: npt.ArrayLike) -> PastData:
    """The forecaster's past at step k: the meter's actuals recorded by c_k (gaps filled,
    see :func:`_filled_weather`)."""
    weather, _ = _filled_weather(ctx, hist, k, ctx.cutoff(k))
    finite = np.asarray(temp_c, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    fallback = float(finite.mean()) if finite.size else float(
        np.mean(ctx.fleet.temp_setpoint_c))
    return PastData(weather[:, 0].copy(), weather[:, 1].copy(), weather[:, 2].copy(), fallback)


def _hvac_of(ctx: SessionContext, hist: History, i: int) -> npt.NDArray[np.int8]:
    """The states the units held during step i: its decision, else (a missed step) the
    last decision before it, else all off."""
    n = ctx.fleet.size
    for j in range(i, -1, -1):
        row = hist.rows.get(j)
        if row is not None:
            hvac = repo.step_hvac_on(row, n)
            if hvac is not None:
                return hvac
    return np.zeros(n, dtype=np.int8)


@dataclass(frozen=True, eq=False)
class UnitInputs:
    """Each unit at t_k: status code (0 fresh, 1 stale, 2 offline), estimated temperature
    [°C] and the masks the stepper takes."""

    status: npt.NDArray[np.int8]
    temp_c: npt.NDArray[np.float64]
    held_on: npt.NDArray[np.bool_]
    held_off: npt.NDArray[np.bool_]
    excluded: npt.NDArray[np.bool_]


def unit_inputs(session: Session, ctx: SessionContext, hist: History, k: int) -> UnitInputs:
    """Each unit's last reading valid at or before t_k among those recorded by c_k,
    classified and propagated to t_k by its own model with its commanded states and the
    measured weather (the forecast weather where the meter is silent)."""
    row, n = ctx.row, ctx.fleet.size
    t_k, cutoff = ctx.clock.t(k), ctx.cutoff(k)
    # readings older than offline_after_steps leave the unit offline; none before t_0
    # counts (the states its unit held before the session are unknown)
    w = min(k, row.offline_after_steps)
    last = repo.last_building_readings(session=session, session_id=row.id, valid_until=t_k,
                                       valid_from=t_k - w * ctx.step, cutoff=cutoff)
    valid_s = np.full(n, np.nan)
    temp = np.full(n, np.nan)
    reported_on = np.full(n, -1, dtype=np.int8)
    for j, bid in enumerate(ctx.building_ids):
        r = last.get(bid)
        if r is not None:
            valid_s[j] = r.valid_at.timestamp()
            temp[j] = r.temp_indoor_c
            if r.hvac_on is not None:
                reported_on[j] = r.hvac_on
    statuses = classify(valid_s, t_k.timestamp(), ctx.t_step_h, row.stale_after_steps,
                        row.offline_after_steps)
    codes = np.array([_CODE[str(s)] for s in statuses], dtype=np.int8)
    weather, _ = _filled_weather(ctx, hist, k, cutoff)
    commanded = np.array([_hvac_of(ctx, hist, i) for i in range(k - w, k)],
                         dtype=np.int8).reshape(w, n)
    drive = (ctx.model.drive_c(weather[k - w:k, 1], weather[k - w:k, 2]).reshape(w, n)
             if w else np.zeros((0, n)))
    estimated = np.asarray(estimate_temperatures_c(ctx.model, temp, valid_s, t_k.timestamp(),
                                                   commanded, drive), dtype=np.float64)
    offline = codes == OFFLINE
    stale = codes == STALE
    thermostat_on = np.where(reported_on >= 0, reported_on == 1,
                             estimated > ctx.fleet.temp_setpoint_c)
    estimated = np.where(offline, ctx.fleet.temp_setpoint_c, estimated)
    return UnitInputs(status=codes, temp_c=estimated, held_on=stale & thermostat_on,
                      held_off=stale & ~thermostat_on, excluded=offline)


def _masks_of(row: LiveStepRow, n: int) -> dict[str, npt.NDArray[np.bool_]]:
    """The masks a stored step was decided with."""
    status = repo.step_unit_status(row, n)
    hvac = repo.step_hvac_on(row, n)
    if status is None or hvac is None:
        return {}
    stale = status == STALE
    return {"held_on": stale & (hvac == 1), "held_off": stale & (hvac == 0),
            "excluded": status == OFFLINE}


def _observe_prev(stepper: LoopStepper, ctx: SessionContext, hist: History, k: int) -> None:
    """Tell the stepper what step k-1 held and its measured weather (recorded by c_k)."""
    if k == 0:
        return
    weather = hist.weather_by(ctx.cutoff(k)).get(k - 1)
    stepper.observe(k - 1, _hvac_of(ctx, hist, k - 1),
                    None if weather is None else weather[1],
                    None if weather is None else weather[2])


def rebuild_stepper(ctx: SessionContext, hist: History, k: int) -> LoopStepper:
    """A stepper in the state the session's steps 0 .. k-1 left it (replayed, not solved),
    step k-1 observed: ready to decide step k."""
    stepper = new_stepper(ctx)
    n = ctx.fleet.size
    for j in range(k):
        _observe_prev(stepper, ctx, hist, j)
        row = hist.rows.get(j)
        decided = row is not None and row.status == LiveStepStatus.DECIDED.value
        temp = (repo.step_floats(row.temp_estimated_c, (n,)) if decided and row is not None
                else None)
        temp_c = temp if temp is not None else ctx.fleet.temp_setpoint_c
        past = past_at(ctx, hist, j, temp_c)
        if decided and row is not None:
            plan = (None if row.plan is None or row.plan_horizon_steps is None
                    else repo.step_floats(row.plan, (n, row.plan_horizon_steps)))
            stepper.replay(j, temp_c, past, _hvac_of(ctx, hist, j), plan,
                           decided_by=row.decided_by, **_masks_of(row, n))
        else:  # missed or failed: the units held what they held, no plan
            stepper.replay(j, temp_c, past, _hvac_of(ctx, hist, j), None)
    _observe_prev(stepper, ctx, hist, k)
    return stepper


# --- one step: prepare and commit ------------------------------------------------------------


@dataclass(eq=False)
class PreparedStep:
    """A decision ready to be committed (nothing written yet).

    Attributes
    ----------
    step_values : the step row's columns once decided
    commands : one per commanded unit (written in dispatch mode only)
    spend : what releasing step k-1 spends (None: nothing, public or silent meter)
    alarms : the alarms the step raises
    outcome : the stepper's outcome (None: not decided, see ``budget_refused``)
    budget_refused : releasing step k-1 would exceed the budget (checked before solving)
    """

    session_id: int
    organisation_id: int
    source_id: int
    k: int
    step_values: dict[str, Any]
    commands: list[dict[str, Any]]
    spend: Spend | None
    alarms: list[dict[str, Any]]
    outcome: StepOutcome | None
    stepper: LoopStepper | None
    budget_refused: bool = False
    released_at: datetime | None = None
    errors: list[str] = field(default_factory=list)


def _alarm(session_id: int, k: int, kind: str, now: datetime, detail: dict[str, Any],
           building_id: str | None = None) -> dict[str, Any]:
    return {"session_id": session_id, "k": k, "kind": kind, "building_id": building_id,
            "detail": detail, "raised_at": now}


def _spend_fits(session: Session, organisation_id: int, source_id: int, spend: Spend) -> None:
    """Raise PrivacyBudgetExceededError when the spend would push a 24-hour window of the
    source's ledger over the organisation's budget (no budget or no Delta Q: nothing
    fits)."""
    org = session.get(OrganisationRow, organisation_id)
    source = source_repo.get_source(session=session, source_id=source_id)
    assert org is not None and source is not None
    cap = org.privacy_budget_epsilon_per_day
    if cap is None or source.sensitivity_kw is None:
        raise PrivacyBudgetExceededError(
            window_start=spend.instant.isoformat(), window_end=spend.instant.isoformat(),
            epsilon_spent=0.0, epsilon_release=float("inf"), epsilon_cap=float(cap or 0.0))
    span = timedelta(hours=WINDOW_H)
    rows = release_repo.source_spends(session=session, source_id=source.id,
                                      start=spend.instant - span, end=spend.instant + span)
    existing = []
    for r in rows:
        existing.append(Spend(r.instant_utc, r.mechanism, float(r.noise_scale_kw)))
    check_release(existing, [spend], sensitivity_kw=float(source.sensitivity_kw),
                  delta=float(org.privacy_delta), epsilon_cap=float(cap))


def prepare_step(db: Database, session_id: int, k: int, worker_id: str, *,
                 stepper: LoopStepper | None = None, wall_clock: Clock = utcnow
                 ) -> PreparedStep | None:
    """Decide step k of the session from what was recorded by c_k (nothing written).

    ``stepper``: this worker's stepper of the session when it decided step k-1 itself
    (None: rebuilt from the stored steps). Returns None when the session or its fleet is
    gone."""
    with db.read() as session:
        ctx = load_context(session, session_id)
        if ctx is None:
            return None
        hist = read_history(session, ctx, k)
        units = unit_inputs(session, ctx, hist, k)
        spend: Spend | None = None
        released: tuple[float, float] | None = None
        meter_prev = hist.weather_by(ctx.cutoff(k)).get(k - 1) if k > 0 else None
        spec = PRIVACY.decode(ctx.row.privacy).spec()
        if meter_prev is not None:
            pv = meter_prev[0]
            if ctx.public[k - 1]:
                released = (0.0, pv)
            else:
                released = (pv - float(ctx.noise_kw[k - 1]), pv)
                spend = Spend(ctx.clock.t(k - 1), spec.mechanism, spec.scale_kw)
        refused = False
        if spend is not None:
            try:
                _spend_fits(session, ctx.row.organisation_id, ctx.row.pv_source_id, spend)
            except PrivacyBudgetExceededError:
                refused = True
    now_s = ctx.clock.now(wall_clock())
    row = ctx.row
    alarms: list[dict[str, Any]] = []
    base = PreparedStep(session_id=session_id, organisation_id=row.organisation_id,
                        source_id=row.pv_source_id, k=k, step_values={}, commands=[],
                        spend=spend, alarms=alarms, outcome=None, stepper=None,
                        budget_refused=refused,
                        released_at=ctx.clock.t(k - 1) if k > 0 else None)
    if refused:
        return base
    if k > 0 and meter_prev is None:
        alarms.append(_alarm(session_id, k, "meter_silent", now_s, {
            "step": k - 1, "valid_at": ctx.clock.t(k - 1).isoformat(),
            "detail": "the meter's row of the step before had not arrived by the cut-off: "
                      "nothing released or spent for it; the fleet follows the forecast"}))
    if stepper is not None and k > 0 and stepper.next_step == k - 1:
        _observe_prev(stepper, ctx, hist, k)  # this worker decided step k-1 itself
    else:
        stepper = rebuild_stepper(ctx, hist, k)
    past = past_at(ctx, hist, k, units.temp_c)
    t0 = time.perf_counter()
    outcome = stepper.decide(k, units.temp_c, past, held_on=units.held_on,
                             held_off=units.held_off, excluded=units.excluded)
    used_s = time.perf_counter() - t0
    stats = outcome.stats
    decided_by = (stats.deadline.decided_by if stats.deadline is not None
                  else ctx.control.controller)
    deadline_s = row.deadline_s
    deadline_met = None if deadline_s is None else bool(used_s <= deadline_s)
    if deadline_met is False:
        alarms.append(_alarm(session_id, k, "deadline_missed", now_s, {
            "deadline_s": deadline_s, "used_s": used_s, "decided_by": decided_by}))
    prev_status = None
    if k > 0 and (prev := hist.rows.get(k - 1)) is not None:
        prev_status = repo.step_unit_status(prev, ctx.fleet.size)
    newly_offline = [ctx.building_ids[j] for j in np.flatnonzero(units.status == OFFLINE)
                     if prev_status is None or prev_status[j] != OFFLINE]
    if newly_offline:
        alarms.append(_alarm(session_id, k, "unit_offline", now_s, {
            "count": len(newly_offline), "building_ids": newly_offline[:100]},
            newly_offline[0] if len(newly_offline) == 1 else None))
    t_k = ctx.clock.t(k)
    valid_from, valid_until = command_window(t_k, ctx.t_step_h, row.command_ttl_s)
    commanded = np.flatnonzero(units.status == FRESH)
    commands = [{"command_id": command_id(session_id, k, ctx.building_ids[j]),
                 "session_id": session_id, "k": k, "building_id": ctx.building_ids[j],
                 "hvac_on": int(outcome.hvac_on[j]), "valid_from": valid_from,
                 "valid_until": valid_until} for j in commanded]
    power = float(ctx.fleet.hvac_power_kw @ outcome.hvac_on.astype(np.float64))
    fc = outcome.forecast
    base.step_values = {
        "status": LiveStepStatus.DECIDED.value, "decided_by": decided_by,
        "worker_id": worker_id, "deadline_met": deadline_met, "solve_wall_s": used_s,
        **repo.encode_step_arrays(plan=outcome.plan, temp_estimated_c=units.temp_c,
                                  hvac_on=outcome.hvac_on, unit_status=units.status),
        "reference_planned_kw": [float(v) for v in outcome.reference_seen_kw],
        "forecast": {"pv_kw": [float(v) for v in fc.pv_kw],
                     "temp_outdoor_c": [float(v) for v in fc.temp_outdoor_c],
                     "ghi_w_m2": [float(v) for v in fc.ghi_w_m2]},
        "released_reference_kw": None if released is None else released[0],
        "released_pv_kw": None if released is None else released[1],
        "fleet_power_kw": power,
        "units_fresh": int(np.count_nonzero(units.status == FRESH)),
        "units_stale": int(np.count_nonzero(units.status == STALE)),
        "units_offline": int(np.count_nonzero(units.status == OFFLINE)),
        "meter_silent": bool(k > 0 and meter_prev is None),
        "stats": {"status": str(stats.status), "wall_s": float(stats.wall_s),
                  "objective": _finite(stats.objective), "gap": _finite(stats.gap),
                  "deadline": None if stats.deadline is None else stats.deadline.as_dict()},
        "error": None,
    }
    base.commands = commands
    base.outcome = outcome
    base.stepper = stepper
    return base


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def commit_step(db: Database, prep: PreparedStep, worker_id: str, *, now: datetime) -> str:
    """Write the prepared step in one transaction while ``worker_id`` holds its lease at
    the wall instant ``now``: ``"decided"``, ``"budget_exhausted"`` or ``"stopped"`` (the
    session stopped meanwhile; the step is recorded failed, nothing released).

    Raises LeaseLostError (and writes nothing) when the lease is not held."""
    with db.write() as session:
        release_repo.lock_organisation(session=session, organisation_id=prep.organisation_id)
        row = repo.get_session(session=session, session_id=prep.session_id, for_update=True)
        if row is None:
            raise LeaseLostError(f"live session {prep.session_id} is gone")
        clock = session_clock(row)
        now_s = clock.now(now)
        decided_at = {"decided_at": now_s, "worker_id": worker_id}
        if row.status not in repo.ACTIVE:
            if not repo.finish_step(session=session, session_id=row.id, k=prep.k,
                                    owner=worker_id, now=now, values={
                                        "status": LiveStepStatus.FAILED.value, **decided_at,
                                        "error": {"reason": f"the session is {row.status}"}}):
                raise LeaseLostError(f"step {prep.k} of live session {row.id}: lease lost")
            return "stopped"
        exhausted = prep.budget_refused
        if prep.spend is not None and not exhausted:
            try:
                _spend_fits(session, row.organisation_id, row.pv_source_id, prep.spend)
            except PrivacyBudgetExceededError:
                exhausted = True
        if exhausted:
            if not repo.finish_step(session=session, session_id=row.id, k=prep.k,
                                    owner=worker_id, now=now, values={
                                        "status": LiveStepStatus.FAILED.value, **decided_at,
                                        "error": {"reason": "budget_exhausted"}}):
                raise LeaseLostError(f"step {prep.k} of live session {row.id}: lease lost")
            repo.set_status(session=session, session_id=row.id,
                            status=LiveSessionStatus.BUDGET_EXHAUSTED.value, now=now_s)
            repo.add_alarms(session=session, rows=[_alarm(row.id, prep.k, "budget_exhausted",
                                                          now_s, {
                "released_at": None if prep.released_at is None
                else prep.released_at.isoformat(),
                "detail": "releasing the reference of the step before would exceed the "
                          "organisation's daily budget: nothing more is released, decided or "
                          "commanded; the units go back to their thermostats when their last "
                          "command expires"})])
            return "budget_exhausted"
        if not repo.finish_step(session=session, session_id=row.id, k=prep.k, owner=worker_id,
                                now=now, values={**prep.step_values, **decided_at}):
            raise LeaseLostError(f"step {prep.k} of live session {row.id}: lease lost")
        if prep.spend is not None:
            release_repo.add_spends(session=session, rows=[{
                "organisation_id": row.organisation_id, "source_id": row.pv_source_id,
                "instant_utc": prep.spend.instant, "run_id": None, "release_id": None,
                "live_session_id": row.id, "mechanism": prep.spend.mechanism,
                "noise_scale_kw": prep.spend.noise_scale_kw, "created_at": now_s}])
        if row.mode == "dispatch":
            repo.add_commands(session=session, rows=[{**c, "created_at": now_s}
                                                     for c in prep.commands])
        repo.add_alarms(session=session, rows=prep.alarms)
        if prep.k >= row.steps - 1:
            repo.set_status(session=session, session_id=row.id,
                            status=LiveSessionStatus.STOPPED.value, now=now_s)
        return "decided"


# --- claiming ------------------------------------------------------------------------------


def claim_step(db: Database, session_id: int, k: int, worker_id: str, *, now: datetime,
               lease_s: float, cutoff_at: datetime) -> bool:
    """Claim step k: insert its row under a lease, or take over a row whose lease expired
    (attempts + 1). False when another worker holds it or it is settled."""
    try:
        with db.write() as session:
            repo.insert_step(session=session, session_id=session_id, k=k,
                             status=LiveStepStatus.DECIDING.value, owner=worker_id, now=now,
                             lease_s=lease_s, cutoff_at=cutoff_at)
        return True
    except IntegrityError:
        pass
    with db.write() as session:
        return repo.take_over_step(session=session, session_id=session_id, k=k,
                                   owner=worker_id, now=now, lease_s=lease_s)


def record_missed(db: Database, session_id: int, k: int, worker_id: str, *, now: datetime,
                  lease_s: float, cutoff_at: datetime, now_s: datetime) -> bool:
    """Record step k ``missed`` (its end passed undecided): no commands. False when
    another worker holds it or it is settled."""
    alarm = _alarm(session_id, k, "step_missed", now_s, {
        "detail": "the step ended before any worker could decide it: no commands"})
    try:
        with db.write() as session:
            repo.insert_step(session=session, session_id=session_id, k=k,
                             status=LiveStepStatus.MISSED.value, owner=None, now=now,
                             lease_s=lease_s, cutoff_at=cutoff_at,
                             values={"decided_at": now_s, "worker_id": worker_id})
            repo.add_alarms(session=session, rows=[alarm])
        return True
    except IntegrityError:
        pass
    with db.write() as session:
        if not repo.take_over_step(session=session, session_id=session_id, k=k,
                                   owner=worker_id, now=now, lease_s=lease_s):
            return False
        repo.finish_step(session=session, session_id=session_id, k=k, owner=worker_id,
                         now=now, values={"status": LiveStepStatus.MISSED.value,
                                          "decided_at": now_s, "worker_id": worker_id})
        repo.add_alarms(session=session, rows=[alarm])
    return True


def fail_step(db: Database, session_id: int, k: int, worker_id: str, *, now: datetime,
              reason: str, session_failed: bool = False) -> bool:
    """Record step k ``failed`` (no commands, nothing released) while ``worker_id`` holds
    its lease, with a ``step_failed`` alarm; ``session_failed``: the session fails too.
    False when the lease is not held."""
    with db.write() as session:
        row = repo.get_session(session=session, session_id=session_id, for_update=True)
        if row is None:
            return False
        now_s = session_clock(row).now(now)
        if not repo.finish_step(session=session, session_id=session_id, k=k, owner=worker_id,
                                now=now, values={"status": LiveStepStatus.FAILED.value,
                                                 "decided_at": now_s, "worker_id": worker_id,
                                                 "error": {"reason": reason[:2000]}}):
            return False
        repo.add_alarms(session=session, rows=[_alarm(session_id, k, "step_failed", now_s,
                                                      {"reason": reason[:2000]})])
        if session_failed:
            repo.set_status(session=session, session_id=session_id,
                            status=LiveSessionStatus.FAILED.value, now=now_s,
                            error={"reason": reason})
    return True


# --- the worker's loop over sessions ------------------------------------------------------------


class LiveStepWorker:
    """One worker's deciding of live steps, with its in-memory stepper per session.

    Parameters
    ----------
    db : the database
    worker_id : the lease owner's name (unique per worker process)
    lease_s : how long a claim lasts [s wall]
    wall_clock : the wall clock (tests inject one)
    """

    def __init__(self, db: Database, worker_id: str, *, lease_s: float = DEFAULT_LEASE_S,
                 wall_clock: Clock = utcnow) -> None:
        self.db = db
        self.worker_id = worker_id
        self.lease_s = float(lease_s)
        self.wall_clock = wall_clock
        self.steppers: dict[int, LoopStepper] = {}

    def decide_due(self, now: datetime | None = None) -> list[tuple[int, int]]:
        """Decide every step whose cut-off has passed, in every running session (missed
        steps recorded); returns the (session, k) decided."""
        with self.db.read() as session:
            ids = repo.active_session_ids(session=session)
        decided: list[tuple[int, int]] = []
        for sid in ids:
            try:
                decided += self._advance(sid, now)
            except Exception:  # one session's trouble never stops the others
                log.exception("live session %s: deciding its due step failed", sid)
                self.steppers.pop(sid, None)
        for sid in list(self.steppers):
            if sid not in ids:
                del self.steppers[sid]
        return decided

    def _wall(self, now: datetime | None) -> datetime:
        return self.wall_clock() if now is None else now

    def lease_for(self, deadline_s: float | None) -> float:
        """The claim's length [s wall]: the step's deadline on top of ``lease_s`` (which
        covers preparing, a replay and the commit), so a solve that keeps its deadline is
        never taken over while it runs."""
        return self.lease_s + max(float(deadline_s or 0.0), 0.0)

    def _advance(self, sid: int, now: datetime | None) -> list[tuple[int, int]]:
        decided: list[tuple[int, int]] = []
        while True:
            wall = self._wall(now)
            with self.db.read() as session:
                row = repo.get_session(session=session, session_id=sid)
                if row is None or row.status not in repo.ACTIVE:
                    return decided
                k = repo.next_open_k(session=session, session_id=sid)
            clock = session_clock(row)
            now_s = clock.now(wall)
            if row.status == LiveSessionStatus.SCHEDULED.value and now_s >= clock.t(0):
                with self.db.write() as session:
                    repo.set_status(session=session, session_id=sid,
                                    status=LiveSessionStatus.RUNNING.value, now=now_s,
                                    from_statuses=[LiveSessionStatus.SCHEDULED.value])
            if k >= row.steps:
                with self.db.write() as session:
                    repo.set_status(session=session, session_id=sid,
                                    status=LiveSessionStatus.STOPPED.value, now=now_s)
                return decided
            cutoff = clock.cutoff(k, row.cutoff_offset_s)
            if now_s < cutoff:
                return decided
            if now_s >= clock.t(k + 1):
                self.steppers.pop(sid, None)
                if not record_missed(self.db, sid, k, self.worker_id, now=wall,
                                     lease_s=self.lease_s, cutoff_at=cutoff, now_s=now_s):
                    return decided
                continue
            if not claim_step(self.db, sid, k, self.worker_id, now=wall,
                              lease_s=self.lease_for(row.deadline_s), cutoff_at=cutoff):
                return decided
            outcome = self.decide_claimed(sid, k, now)
            if outcome != "decided":
                return decided
            decided.append((sid, k))

    def decide_claimed(self, sid: int, k: int, now: datetime | None = None) -> str:
        """Prepare and commit step k, claimed by this worker: the commit's outcome, or
        ``"lease_lost"``."""
        stepper = self.steppers.pop(sid, None)  # decided step k-1 here: k-1 not observed
        try:
            prep = prepare_step(self.db, sid, k, self.worker_id, stepper=stepper,
                                wall_clock=lambda: self._wall(now))
            if prep is None:
                fail_step(self.db, sid, k, self.worker_id, now=self._wall(now),
                          reason="the session's fleet was deleted", session_failed=True)
                return "failed"
            outcome = commit_step(self.db, prep, self.worker_id, now=self._wall(now))
        except LeaseLostError:
            log.warning("live session %s step %s: lease lost, decision dropped", sid, k)
            return "lease_lost"
        except Exception as err:  # deciding it would fail again: record it, go on
            log.exception("live session %s step %s failed", sid, k)
            fail_step(self.db, sid, k, self.worker_id, now=self._wall(now),
                      reason=f"{type(err).__name__}: {err}")
            return "failed"
        if outcome == "decided" and prep.stepper is not None:
            self.steppers[sid] = prep.stepper
        return outcome


_WORKERS: dict[tuple[int, str], LiveStepWorker] = {}


def decide_due_steps(db: Database, worker_id: str, now: datetime | None = None
                     ) -> list[tuple[int, int]]:
    """Decide every due step of every running session as ``worker_id`` (docs/live.md,
    Deciding step k); the worker's steppers are kept between calls. ``now``: the wall
    instant (default the wall clock)."""
    key = (id(db), worker_id)
    worker = _WORKERS.get(key)
    if worker is None or worker.db is not db:
        worker = _WORKERS[key] = LiveStepWorker(db, worker_id)
    return worker.decide_due(now)
