"""Live sessions (docs/live.md): create, read, change, delete a session; ingest its
telemetry; read its commands, steps and status, and the public link's release.

No HTTP: errors are the domain's (``NotFoundError``, ``ConflictError``,
``InvalidParameterError``, ``PrivacyBudgetNotSetError``); ``dpflex.api`` maps them.
Deciding the steps is :mod:`dpflex.services.live_steps`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dpflex.core.budget_figures import epsilon_left
from dpflex.core.controllers import MAX_SOLVE_TIME_LIMIT_S, ControlSpec
from dpflex.core.errors import (
    ConflictError,
    InvalidParameterError,
    NotFoundError,
    PrivacyBudgetNotSetError,
)
from dpflex.core.ledger import WINDOW_H, Spend, ledger_windows
from dpflex.core.live.clock import SessionClock, next_boundary
from dpflex.core.live.noise import session_noise_kw, session_public
from dpflex.core.physical_ranges import PROFILE_RANGES, PV_KW, TELEMETRY_RANGES, PhysicalRange
from dpflex.core.privacy import DailyTargetRequest, PrivacySpec, privacy_accounting
from dpflex.core.public_instants import steps_per_day_private
from dpflex.io.live_telemetry import BuildingReading, MeterReading
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import live_sessions as repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import releases as release_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import (
    LiveSessionRow,
    LiveSessionStatus,
    LiveStepStatus,
    OrganisationRow,
    UserRow,
)
from dpflex.storage.records import ACCOUNTING, CONTROL, PRIVACY

from .audit import Actor, record
from .releases import no_sensitivity_reason
from .runs import stored_privacy
from .tokens import new_token, token_hash

MODES = ("shadow", "dispatch")
MAX_STEPS = 31 * 24 * 60
"""Longest planned session [steps] (a month of one-minute steps)."""
MAX_SPEED = 10_000.0
"""Fastest simulated clock [x wall]."""
MAX_COMMAND_TTL_S = 24 * 3600.0
LIVE_FORECASTS_REFUSED = ("perfect", "uploaded")
SESSION_ENDED = (LiveSessionStatus.STOPPED.value, LiveSessionStatus.BUDGET_EXHAUSTED.value,
                 LiveSessionStatus.FAILED.value)
"""The statuses of a session that decides no more steps."""
STEP_DECIDING = LiveStepStatus.DECIDING.value
"""A step claimed by a worker and not yet settled (decided, missed or failed)."""


def _required(value: float | None) -> float:
    """A figure every stored session's privacy record holds (written at its creation)."""
    if value is None:
        raise ValueError("a live session's stored privacy settings lack a figure")
    return value


def _utc(t: datetime, parameter: str) -> datetime:
    if t.tzinfo is None or t.utcoffset() is None:
        raise InvalidParameterError(parameter, f"must carry a UTC offset, got {t.isoformat()}")
    return t.astimezone(UTC)


def session_clock(row: LiveSessionRow) -> SessionClock:
    return SessionClock(row.start_at, row.step_minutes, row.steps, row.speed, row.wall_origin)


# --- requests and views ----------------------------------------------------------------


@dataclass
class LiveSessionRequest:
    """What an operator asks for (docs/live.md, The session); ``None`` takes the default."""

    fleet_id: int
    pv_source_id: int
    epsilon_per_day: float
    delta: float | None = None
    control: dict[str, Any] = field(default_factory=dict)
    step_minutes: int = 10
    start_at: datetime | None = None
    steps: int | None = None
    speed: float | None = None
    mode: str = "shadow"
    deadline_s: float | None = None
    cutoff_offset_s: float = 30.0
    stale_after_steps: int = 2
    offline_after_steps: int = 6
    command_ttl_s: float | None = None
    seed: int | None = None


@dataclass(frozen=True)
class LiveSessionView:
    """A session as the API shows it (session time in UTC; ``public_token`` only in
    the answer to its creation, the token is not stored)."""

    id: int
    fleet_id: int | None
    fleet_name: str
    pv_source_id: int
    status: str
    mode: str
    step_minutes: int
    start_at: datetime
    steps: int
    speed: float | None
    clock: dict[str, Any]
    n_buildings: int
    epsilon_per_day: float | None
    delta: float | None
    noise_scale_kw: float
    epsilon_per_step: float
    steps_per_day_private: int | None
    seeded: bool
    control: dict[str, Any]
    deadline_s: float | None
    cutoff_offset_s: float
    stale_after_steps: int
    offline_after_steps: int
    command_ttl_s: float
    now: datetime
    next_step: int | None
    steps_decided: int
    has_public_link: bool
    created_at: datetime
    stopped_at: datetime | None
    error: dict[str, Any] | None
    public_token: str | None = None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _jsonable(asdict(self))
        return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.astimezone(UTC).isoformat()
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def effective_status(row: LiveSessionRow, now: datetime) -> str:
    """The stored status, with ``scheduled`` / ``running`` read from the clock (a worker
    moves the row; the clock does not wait for it)."""
    if row.status not in repo.ACTIVE:
        return row.status
    return (LiveSessionStatus.SCHEDULED.value if now < row.start_at
            else LiveSessionStatus.RUNNING.value)


def _view(session: Session, row: LiveSessionRow, wall: datetime,
          public_path: str | None = None) -> LiveSessionView:
    clock = session_clock(row)
    now = clock.now(wall)
    decided = sum(1 for s in repo.steps_of(session=session, session_id=row.id)
                  if s.status != LiveStepStatus.DECIDING.value)
    status = effective_status(row, now)
    next_step = None
    if status in repo.ACTIVE:
        next_step = min(row.steps, max(0, repo.next_open_k(session=session, session_id=row.id)))
        if next_step >= row.steps:
            next_step = None
    p = PRIVACY.decode(row.privacy)
    target = p.daily_target
    return LiveSessionView(
        id=row.id, fleet_id=row.fleet_id, fleet_name=row.fleet_name,
        pv_source_id=row.pv_source_id, status=status, mode=row.mode,
        step_minutes=row.step_minutes, start_at=clock.t(0), steps=row.steps, speed=row.speed,
        clock={"speed": row.speed, "wall_origin": clock.wall_origin},
        n_buildings=row.n_buildings,
        epsilon_per_day=None if target is None else target.epsilon_per_day,
        delta=None if target is None else target.delta,
        noise_scale_kw=float(_required(p.scale_kw)), epsilon_per_step=float(_required(p.epsilon)),
        steps_per_day_private=None if target is None else target.steps_per_day_private,
        seeded=p.seeded, control=dict(row.control), deadline_s=row.deadline_s,
        cutoff_offset_s=row.cutoff_offset_s, stale_after_steps=row.stale_after_steps,
        offline_after_steps=row.offline_after_steps, command_ttl_s=row.command_ttl_s,
        now=now, next_step=next_step, steps_decided=decided,
        has_public_link=row.public_token_hash is not None,
        created_at=row.created_at, stopped_at=row.stopped_at, error=row.error,
        public_token=public_path)


# --- creating a session ------------------------------------------------------------------


def _check_int(parameter: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise InvalidParameterError(parameter, f"must be an integer in [{low}, {high}], "
                                    f"got {value!r}")
    return value


def _check_number(parameter: str, value: object, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and low <= value <= high):
        raise InvalidParameterError(parameter, f"must be a number in [{low:g}, {high:g}], "
                                    f"got {value!r}")
    return float(value)


def control_spec(control: dict[str, Any], deadline_s: float | None) -> ControlSpec:
    """The session's controller settings, validated as a run's are (errors name
    ``control.<field>``); ``deadline_s`` (when given) is the controller's deadline. A
    session has no actuals of the future and no uploaded forecast: ``perfect`` and
    ``uploaded`` are refused."""
    values = dict(control)
    if deadline_s is not None:
        values["deadline_s"] = deadline_s
    known = set(ControlSpec.__dataclass_fields__)
    for name in values:
        if name not in known:
            raise InvalidParameterError(f"control.{name}", "is not a control setting")
    try:
        spec = ControlSpec(**values)
    except InvalidParameterError as err:
        raise type(err)(f"control.{err.parameter}", err.detail) from err
    if spec.forecast in LIVE_FORECASTS_REFUSED:
        raise InvalidParameterError(
            "control.forecast", f"{spec.forecast!r} is not available to a live session: it "
            "plans on forecasts issued from the meter's past only")
    return spec


def _check_request(req: LiveSessionRequest, now: datetime) -> tuple[datetime, int, float]:
    """(start_at, steps, command_ttl_s) of a valid request."""
    minutes = _check_int("step_minutes", req.step_minutes, 1, 60)
    if 1440 % minutes:
        raise InvalidParameterError("step_minutes", f"must divide a day (1440 min), got "
                                    f"{minutes}")
    step = timedelta(minutes=minutes)
    if req.start_at is None:
        start = next_boundary(now, minutes)
    else:
        start = _utc(req.start_at, "start_at")
        midnight = start.replace(hour=0, minute=0, second=0, microsecond=0)
        if (start - midnight) % step:
            raise InvalidParameterError("start_at", f"must be aligned to the step "
                                        f"({minutes} min from midnight UTC), got "
                                        f"{start.isoformat()}")
    steps = (1440 // minutes if req.steps is None
             else _check_int("steps", req.steps, 1, MAX_STEPS))
    if req.speed is not None:
        _check_number("speed", req.speed, 1e-3, MAX_SPEED)
        if req.speed <= 0:
            raise InvalidParameterError("speed", "must be > 0")
    if req.mode not in MODES:
        raise InvalidParameterError("mode", f"must be one of {', '.join(MODES)}, got "
                                    f"{req.mode!r}")
    if req.deadline_s is not None:
        _check_number("deadline_s", req.deadline_s, 0.0, MAX_SOLVE_TIME_LIMIT_S)
    half = minutes * 30.0
    _check_number("cutoff_offset_s", req.cutoff_offset_s, -half, half)
    stale = _check_int("stale_after_steps", req.stale_after_steps, 1, 10_000)
    _check_int("offline_after_steps", req.offline_after_steps, stale, 10_000)
    ttl = minutes * 60.0 if req.command_ttl_s is None else _check_number(
        "command_ttl_s", req.command_ttl_s, 0.0, MAX_COMMAND_TTL_S)
    return start, steps, ttl


def _actor(session: Session, org_id: int, user_id: int | None) -> Actor:
    user = None if user_id is None else session.get(UserRow, user_id)
    return Actor(org_id, user_id, user.email if user is not None else f"user {user_id}")


@dataclass(frozen=True)
class CalendarDraw:
    """A session's privacy over its calendar t_0 ... t_{K-1}: the spec calibrated over its
    private steps per 24 hours, the accounting, the noise of every step (0 at a public
    one) and which steps are public (sun more than 6 degrees below the horizon at the
    source's location)."""

    spec: Any
    accounting: dict[str, Any]
    noise_kw: np.ndarray
    public: np.ndarray
    privacy: dict[str, Any]


def draw_calendar(target: DailyTargetRequest, start: datetime, steps: int, step_minutes: int,
                  location: tuple[float, float] | None) -> CalendarDraw:
    """Calibrate ``target`` over the calendar starting at ``start`` and draw its noise."""
    t_step_h = step_minutes / 60.0
    instants = [start + timedelta(hours=k * t_step_h) for k in range(steps)]
    mask = session_public(instants, t_step_h, location)
    public = np.zeros(steps, dtype=bool) if mask is None else mask
    per_day = (steps_per_day_private(instants, t_step_h) if location is None
               else steps_per_day_private(instants, t_step_h, location[0], location[1]))
    spec = target.calibrate(per_day)
    accounting = ACCOUNTING.encode(privacy_accounting(spec, steps, t_step_h, public=public,
                                                      steps_per_day_private=per_day))
    return CalendarDraw(spec, accounting, session_noise_kw(spec, public), public,
                        stored_privacy(spec, location))


def create_session(db: Database, org_id: int, user_id: int | None, req: LiveSessionRequest,
                   *, actor: Actor | None = None, wall: datetime | None = None
                   ) -> LiveSessionView:
    """Store a new session of the organisation, audited in the same transaction.

    The privacy is a daily target calibrated over the session's private steps per 24
    hours at its PV source's location (public instants: sun more than 6 degrees below
    the horizon), against the source's Delta Q; the noise of every step is drawn now.

    Raises
    ------
    NotFoundError
        no such fleet or PV source in the organisation (naming ``fleet_id`` /
        ``pv_source_id``)
    ConflictError
        the source has no Delta Q
    PrivacyBudgetNotSetError
        the organisation has no privacy budget (nothing could be released)
    InvalidParameterError
        naming the field
    """
    wall = utcnow() if wall is None else wall
    start, steps, ttl = _check_request(req, wall)
    control = control_spec(req.control, req.deadline_s)
    with db.read() as session:
        fleet_row = fleet_repo.get_fleet(session=session, fleet_id=req.fleet_id,
                                         organisation_id=org_id)
        if fleet_row is None:
            raise NotFoundError("fleet", req.fleet_id, field="fleet_id")
        source = source_repo.get_source(session=session, source_id=req.pv_source_id,
                                        organisation_id=org_id)
        if source is None:
            raise NotFoundError("pv_source", req.pv_source_id, field="pv_source_id")
        if source.sensitivity_kw is None:
            raise ConflictError(no_sensitivity_reason(source), field="pv_source_id")
        org = session.get(OrganisationRow, org_id)
        assert org is not None
        if org.privacy_budget_epsilon_per_day is None:
            raise PrivacyBudgetNotSetError(
                "no privacy budget is set for your organisation, so a live session could "
                "release nothing until an admin sets its privacy_budget_epsilon_per_day")
        location = (None if source.latitude is None or source.longitude is None
                    else (float(source.latitude), float(source.longitude)))
        delta = float(org.privacy_delta) if req.delta is None else req.delta
        sensitivity_kw = float(source.sensitivity_kw)
        building_ids = [b.building_id for b in fleet_row.buildings]
    target = DailyTargetRequest(epsilon_per_day=req.epsilon_per_day, delta=delta,
                                sensitivity_kw=sensitivity_kw, seed=req.seed)
    draw = draw_calendar(target, start, steps, req.step_minutes, location)
    spec, accounting, noise, public = draw.spec, draw.accounting, draw.noise_kw, draw.public
    token = None if spec.seeded else new_token()
    privacy = draw.privacy
    with db.write() as session:
        who = actor or _actor(session, org_id, user_id)
        fleet_row = fleet_repo.get_fleet(session=session, fleet_id=req.fleet_id,
                                         organisation_id=org_id, for_update=True)
        if fleet_row is None:
            raise NotFoundError("fleet", req.fleet_id, field="fleet_id")
        row = repo.create_session(
            session=session,
            values={
                "organisation_id": org_id, "fleet_id": fleet_row.id,
                "fleet_name": fleet_row.name, "pv_source_id": req.pv_source_id,
                "status": (LiveSessionStatus.SCHEDULED.value
                           if req.speed is None and wall < start
                           else LiveSessionStatus.RUNNING.value),
                "mode": req.mode, "step_minutes": req.step_minutes, "start_at": start,
                "steps": steps, "speed": req.speed,
                "wall_origin": wall if req.speed is not None else None,
                "n_buildings": len(building_ids), "control": CONTROL.encode(control),
                "privacy": privacy, "accounting": accounting,
                "deadline_s": control.deadline_s, "cutoff_offset_s": float(req.cutoff_offset_s),
                "stale_after_steps": req.stale_after_steps,
                "offline_after_steps": req.offline_after_steps, "command_ttl_s": ttl,
                "public_token_hash": None if token is None else token_hash(token),
                "error": None, "created_by": user_id, "created_at": wall, "stopped_at": None,
            },
            building_ids=building_ids, noise_kw=noise, public=public)
        record(session, who, "live_session_created", f"live session {row.id}", {
            "fleet_id": fleet_row.id, "pv_source_id": req.pv_source_id, "mode": req.mode,
            "steps": steps, "step_minutes": req.step_minutes,
            "start_at": start.isoformat(), "epsilon_per_day": req.epsilon_per_day,
            "delta": delta, "noise_scale_kw": spec.scale_kw, "seeded": spec.seeded})
        return _view(session, row, wall,
                     token)


def _row(session: Session, org_id: int, session_id: int, *, for_update: bool = False
         ) -> LiveSessionRow:
    row = repo.get_session(session=session, session_id=session_id, organisation_id=org_id,
                           for_update=for_update)
    if row is None:
        raise NotFoundError("live_session", session_id)
    return row


def get_session(db: Database, org_id: int, session_id: int, *, wall: datetime | None = None
                ) -> LiveSessionView:
    with db.read() as session:
        return _view(session, _row(session, org_id, session_id), wall or utcnow())


def list_sessions(db: Database, org_id: int, *, wall: datetime | None = None
                  ) -> list[LiveSessionView]:
    wall = wall or utcnow()
    with db.read() as session:
        return [_view(session, r, wall)
                for r in repo.list_sessions(session=session, organisation_id=org_id)]


def start_instant(now: datetime, step_minutes: int, cutoff_offset_s: float) -> datetime:
    """Where a session started at ``now`` begins: the first step boundary at or after the
    start of the step under way whose cut-off is still ahead (the step under way when its
    cut-off has not passed, else the next)."""
    step = timedelta(minutes=step_minutes)
    t = next_boundary(now, step_minutes)
    if t > now:
        t -= step
    while t + timedelta(seconds=cutoff_offset_s) <= now:
        t += step
    return t


def _not_started_reason(session: Session, row: LiveSessionRow, now: datetime) -> str | None:
    """Why the session cannot start now (None: it can)."""
    if row.status not in repo.ACTIVE:
        return f"live session {row.id} is {row.status}: it cannot start"
    if row.speed is not None:
        return (f"live session {row.id} is running: a simulated clock starts when its "
                "session is created")
    start = row.start_at
    if now >= start or repo.steps_of(session=session, session_id=row.id):
        return (f"live session {row.id} is running: it started at {start.isoformat()}, "
                "it cannot start again")
    return None


def _start(session: Session, row: LiveSessionRow, wall: datetime) -> dict[str, Any]:
    """Move a scheduled session's t_0 to :func:`start_instant` of now, its privacy
    calibrated again and its noise drawn again over the new calendar (the public steps
    move with it; nothing was released yet, so nothing is spent); what the audit says."""
    now = session_clock(row).now(wall)
    reason = _not_started_reason(session, row, now)
    if reason is not None:
        raise ConflictError(reason)
    before = row.start_at
    start = start_instant(now, row.step_minutes, row.cutoff_offset_s)
    p = PRIVACY.decode(row.privacy)
    if p.daily_target is None or p.sensitivity_kw is None:  # pragma: no cover - always set
        raise ConflictError(f"live session {row.id} has no daily privacy target: it cannot start")
    target = DailyTargetRequest(
        epsilon_per_day=p.daily_target.epsilon_per_day, delta=p.daily_target.delta,
        sensitivity_kw=p.sensitivity_kw, mechanism=p.mechanism, seed=p.seed)
    draw = draw_calendar(target, start, row.steps, row.step_minutes, p.location)
    if not repo.set_calendar(session=session, session_id=row.id, start_at=start,
                             privacy=draw.privacy, accounting=draw.accounting,
                             noise_kw=draw.noise_kw, public=draw.public):
        raise ConflictError(f"live session {row.id} has started meanwhile: it cannot start "
                            "again")
    return {"started": True, "start_at_before": before.isoformat(),
            "start_at": start.isoformat(), "noise_scale_kw": draw.spec.scale_kw}


def start_session(db: Database, org_id: int, user_id: int | None, session_id: int, *,
                  actor: Actor | None = None, wall: datetime | None = None
                  ) -> LiveSessionView:
    """Start a scheduled session (the wall clock, t_0 still ahead) now, audited: t_0 moves
    to :func:`start_instant` of now and the noise is drawn again over the new calendar
    (:func:`_start`). A session that has started, ended or runs a simulated clock cannot
    start (ConflictError)."""
    wall = wall or utcnow()
    with db.write() as session:
        row = _row(session, org_id, session_id, for_update=True)
        detail = _start(session, row, wall)
        record(session, actor or _actor(session, org_id, user_id), "live_session_changed",
               f"live session {row.id}", detail)
        session.flush()
        session.refresh(row)
        return _view(session, row, wall)


def update_session(db: Database, org_id: int, user_id: int | None, session_id: int, *,
                   mode: str | None = None, stop: bool = False, actor: Actor | None = None,
                   wall: datetime | None = None) -> LiveSessionView:
    """Switch the mode (shadow / dispatch) or stop the session (audited). A stopped,
    exhausted or failed session cannot change (ConflictError)."""
    wall = wall or utcnow()
    if mode is not None and mode not in MODES:
        raise InvalidParameterError("mode", f"must be one of {', '.join(MODES)}, got {mode!r}")
    with db.write() as session:
        row = _row(session, org_id, session_id, for_update=True)
        if row.status not in repo.ACTIVE:
            raise ConflictError(f"live session {session_id} is {row.status}: it cannot change")
        detail: dict[str, Any] = {}
        if mode is not None and mode != row.mode:
            detail.update(mode_before=row.mode, mode=mode)
            repo.set_mode(session=session, session_id=row.id, mode=mode)
        if stop:
            detail["stopped"] = True
            repo.set_status(session=session, session_id=row.id,
                            status=LiveSessionStatus.STOPPED.value,
                            now=session_clock(row).now(wall))
        if detail:
            record(session, actor or _actor(session, org_id, user_id), "live_session_changed",
                   f"live session {row.id}", detail)
        session.flush()
        session.refresh(row)
        return _view(session, row, wall)


def delete_session(db: Database, org_id: int, user_id: int | None, session_id: int, *,
                   actor: Actor | None = None) -> None:
    """Delete the session and everything it recorded; its privacy spends stay (what was
    released stays spent)."""
    with db.write() as session:
        row = _row(session, org_id, session_id, for_update=True)
        repo.delete_session(session=session, session_id=row.id)
        record(session, actor or _actor(session, org_id, user_id), "live_session_deleted",
               f"live session {row.id}", {"fleet_id": row.fleet_id, "status": row.status})


# --- telemetry -----------------------------------------------------------------------


@dataclass(frozen=True)
class IngestResult:
    """What one telemetry request did: readings stored, identical repeats, and readings
    stored for a step already past its cut-off (never used for it)."""

    accepted: int
    duplicates: int
    late: int

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def _in_range(parameter: str, who: str, value: object, allowed: PhysicalRange) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not allowed.contains(
            float(value)):
        raise InvalidParameterError(parameter, f"{who}: {value!r} is outside the physical "
                                    f"range ({allowed.words()})")
    return float(value)


def _check_instant(parameter: str, who: str, value: object, now: datetime) -> datetime:
    if not isinstance(value, datetime):
        raise InvalidParameterError(parameter, f"{who}: must be an instant, got {value!r}")
    t = _utc(value, parameter)
    if t > now:
        raise InvalidParameterError(parameter, f"{who}: {t.isoformat()} is later than the "
                                    f"session's now, {now.isoformat()}")
    return t


def _checked_buildings(buildings: list[BuildingReading], known: set[str], now: datetime
                       ) -> list[tuple[str, datetime, float, int | None]]:
    out = []
    for i, b in enumerate(buildings):
        where = f"buildings[{i}]"
        if not isinstance(b.building_id, str) or b.building_id not in known:
            raise InvalidParameterError(f"{where}.building_id",
                                        f"unknown building {b.building_id!r}: not in the "
                                        "session's fleet")
        who = f"building {b.building_id!r}"
        t = _check_instant(f"{where}.valid_at", who, b.valid_at, now)
        temp = _in_range(f"{where}.temp_indoor_c", who, b.temp_indoor_c,
                         TELEMETRY_RANGES["temp_indoor_c"])
        hvac = None
        if b.hvac_on is not None:
            if isinstance(b.hvac_on, bool) or b.hvac_on not in (0, 1):
                raise InvalidParameterError(f"{where}.hvac_on",
                                            f"{who}: must be 0 or 1, got {b.hvac_on!r}")
            hvac = int(b.hvac_on)
        out.append((b.building_id, t, temp, hvac))
    return out


def _checked_meter(meter: list[MeterReading], clock: SessionClock, steps: int, now: datetime
                   ) -> list[tuple[datetime, float, float, float]]:
    out = []
    for i, m in enumerate(meter):
        where = f"meter[{i}]"
        t = _check_instant(f"{where}.valid_at", "meter", m.valid_at, now)
        k = clock.step_of(t)
        if not 0 <= k < steps or clock.t(k) != t:
            raise InvalidParameterError(
                f"{where}.valid_at", f"meter: {t.isoformat()} is not a step boundary of the "
                f"session (t_0 = {clock.t(0).isoformat()}, every "
                f"{clock.step_minutes} min, {steps} steps)")
        pv = _in_range(f"{where}.pv_kw", "meter", m.pv_kw, PV_KW)
        temp = _in_range(f"{where}.temp_outdoor_c", "meter", m.temp_outdoor_c,
                         PROFILE_RANGES["temp_outdoor_c"])
        ghi = _in_range(f"{where}.ghi_w_m2", "meter", m.ghi_w_m2, PROFILE_RANGES["ghi_w_m2"])
        out.append((t, max(pv, 0.0), temp, ghi))  # night draw clipped, as profiles are
    return out


def _first_step_using(clock: SessionClock, t: datetime) -> int:
    """The first step whose decision a building reading valid at ``t`` can inform
    (t_j >= t)."""
    k = clock.step_of(t)
    return k if clock.t(k) >= t else k + 1


def ingest_telemetry(db: Database, org_id: int, session_id: int, meter: list[MeterReading],
                     buildings: list[BuildingReading], *, wall: datetime | None = None
                     ) -> IngestResult:
    """Store the readings (docs/live.md, Telemetry in): all or nothing.

    Idempotent on (building, valid_at) and on the meter's valid_at: an identical repeat
    is a duplicate; a different value for a stored key is refused (ConflictError naming
    the building and instant). An unknown building, a value outside its physical range, a
    ``valid_at`` later than the session's now or a meter ``valid_at`` off the step grid is
    refused (InvalidParameterError naming the reading and field). ``recorded_at`` is the
    session's now.
    """
    wall = wall or utcnow()
    for attempt in range(2):
        try:
            return _ingest(db, org_id, session_id, meter, buildings, wall)
        except IntegrityError:  # a concurrent request stored one of the keys first
            if attempt:
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _ingest(db: Database, org_id: int, session_id: int, meter: list[MeterReading],
            buildings: list[BuildingReading], wall: datetime) -> IngestResult:
    with db.write() as session:
        row = _row(session, org_id, session_id)
        if row.status not in repo.ACTIVE:
            raise ConflictError(f"live session {session_id} is {row.status}: it takes no "
                                "more telemetry")
        clock = session_clock(row)
        now = clock.now(wall)
        known = set(repo.building_ids(row))
        b_rows = _checked_buildings(buildings, known, now)
        m_rows = _checked_meter(meter, clock, row.steps, now)
        offset = row.cutoff_offset_s
        accepted = duplicates = late = 0
        new_b: dict[tuple[str, datetime], tuple[float, int | None]] = {}
        stored_b = repo.building_readings_at(session=session, session_id=row.id,
                                             keys=[(b, t) for b, t, _, _ in b_rows])
        for building, t, temp, hvac in b_rows:
            key = (building, t)
            old = stored_b.get(key)
            before = (old.temp_indoor_c, old.hvac_on) if old is not None else new_b.get(key)
            if before is not None:
                if before != (temp, hvac):
                    raise ConflictError(
                        f"building {building!r} at {t.isoformat()} was recorded as "
                        f"temp_indoor_c {before[0]!r}, hvac_on {before[1]!r}; the first value "
                        f"recorded stands (got {temp!r}, {hvac!r})",
                        field="buildings")
                duplicates += 1
                continue
            new_b[key] = (temp, hvac)
            accepted += 1
            if now > clock.cutoff(_first_step_using(clock, t), offset):
                late += 1
        new_m: dict[datetime, tuple[float, float, float]] = {}
        stored_m = repo.meter_readings_at(session=session, session_id=row.id,
                                          instants=[t for t, *_ in m_rows])
        for t, pv, temp, ghi in m_rows:
            old_m = stored_m.get(t)
            before_m = ((old_m.pv_kw, old_m.temp_outdoor_c, old_m.ghi_w_m2)
                        if old_m is not None else new_m.get(t))
            if before_m is not None:
                if before_m != (pv, temp, ghi):
                    raise ConflictError(
                        f"the meter's row at {t.isoformat()} was recorded as pv_kw "
                        f"{before_m[0]!r}, temp_outdoor_c {before_m[1]!r}, ghi_w_m2 "
                        f"{before_m[2]!r}; the first value recorded stands", field="meter")
                duplicates += 1
                continue
            new_m[t] = (pv, temp, ghi)
            accepted += 1
            if now > clock.cutoff(clock.step_of(t) + 1, offset):
                late += 1
        repo.add_building_readings(session=session, rows=[
            {"session_id": row.id, "building_id": b, "valid_at": t, "recorded_at": now,
             "temp_indoor_c": temp, "hvac_on": hvac} for (b, t), (temp, hvac) in new_b.items()])
        repo.add_meter_readings(session=session, rows=[
            {"session_id": row.id, "valid_at": t, "recorded_at": now, "pv_kw": pv,
             "temp_outdoor_c": temp, "ghi_w_m2": ghi} for t, (pv, temp, ghi) in new_m.items()])
        return IngestResult(accepted=accepted, duplicates=duplicates, late=late)


def spec_of(row: LiveSessionRow) -> PrivacySpec:
    """The session's calibrated privacy spec."""
    return PRIVACY.decode(row.privacy).spec()


# --- reading what a session did --------------------------------------------------------


@dataclass(frozen=True)
class CommandView:
    """One command to one unit (docs/live.md, Deciding step k, 4)."""

    seq: int
    command_id: str
    k: int
    building_id: str
    hvac_on: int
    valid_from: datetime
    valid_until: datetime

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _jsonable(asdict(self))
        return out


def commands_since(db: Database, org_id: int, session_id: int, since: int, limit: int
                   ) -> tuple[list[CommandView], int]:
    """The session's commands with sequence number > ``since`` (at most ``limit``, in
    order) and the ``next_since`` to ask with next."""
    if isinstance(since, bool) or not isinstance(since, int) or since < 0:
        raise InvalidParameterError("since", f"must be an integer >= 0, got {since!r}")
    if isinstance(limit, bool) or not isinstance(limit, int) or not 1 <= limit <= 100_000:
        raise InvalidParameterError("limit", f"must be an integer in [1, 100000], got "
                                    f"{limit!r}")
    with db.read() as session:
        row = _row(session, org_id, session_id)
        rows = repo.commands_since(session=session, session_id=row.id, since=since,
                                   limit=limit)
    views = [CommandView(seq=r.seq, command_id=r.command_id, k=r.k, building_id=r.building_id,
                         hvac_on=r.hvac_on, valid_from=r.valid_from,
                         valid_until=r.valid_until) for r in rows]
    return views, (views[-1].seq if views else since)


@dataclass(frozen=True)
class StepView:
    """One step as the operator sees it: who decided it and how, the units, the power the
    fleet was commanded to and the reference it tracked (known once step k+1 released it).

    Attributes
    ----------
    reference_kw : r_k = pv_k - n_k, released by step k+1 (None: not yet, or never)
    reference_planned_kw : what the controller planned on for step k [kW]
    tracking_error_kw : fleet_power_kw - reference_kw [kW] (None until released)
    """

    k: int
    valid_from: datetime
    status: str
    decided_by: str | None
    deadline_met: bool | None
    attempts: int
    worker_id: str | None
    solve_wall_s: float | None
    units_fresh: int | None
    units_stale: int | None
    units_offline: int | None
    meter_silent: bool | None
    fleet_power_kw: float | None
    reference_planned_kw: float | None
    reference_kw: float | None
    tracking_error_kw: float | None
    error: dict[str, Any] | None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _jsonable(asdict(self))
        return out


def _step_views(session: Session, row: LiveSessionRow) -> list[StepView]:
    clock = session_clock(row)
    rows = repo.steps_of(session=session, session_id=row.id)
    released = {r.k - 1: r.released_reference_kw for r in rows
                if r.released_reference_kw is not None}
    out = []
    for r in rows:
        ref = released.get(r.k)
        planned = r.reference_planned_kw[0] if r.reference_planned_kw else None
        out.append(StepView(
            k=r.k, valid_from=clock.t(r.k), status=r.status, decided_by=r.decided_by,
            deadline_met=r.deadline_met, attempts=r.attempts, worker_id=r.worker_id,
            solve_wall_s=r.solve_wall_s, units_fresh=r.units_fresh, units_stale=r.units_stale,
            units_offline=r.units_offline, meter_silent=r.meter_silent,
            fleet_power_kw=r.fleet_power_kw, reference_planned_kw=planned, reference_kw=ref,
            tracking_error_kw=(None if ref is None or r.fleet_power_kw is None
                               else r.fleet_power_kw - ref),
            error=r.error))
    return out


def session_steps(db: Database, org_id: int, session_id: int) -> list[StepView]:
    """Every step the session settled or is deciding, in order."""
    with db.read() as session:
        return _step_views(session, _row(session, org_id, session_id))


@dataclass(frozen=True)
class AlarmView:
    id: int
    k: int | None
    kind: str
    building_id: str | None
    detail: dict[str, Any] | None
    raised_at: datetime

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _jsonable(asdict(self))
        return out


@dataclass(frozen=True)
class LiveStatusView:
    """Where a session stands now.

    Attributes
    ----------
    now : the session's now (UTC)
    next_step, next_cutoff : the next step to decide and its cut-off (None: none left)
    units_fresh, units_stale, units_offline : as of the last decided step
    epsilon_left_24h : what remains of the budget in the 24-hour window ending now on
        the source's ledger (None: no budget or no Delta Q)
    meter_silent : the last decided step found the meter's row of the step before missing
    alarms : the latest alarms, newest first
    """

    session_id: int
    status: str
    mode: str
    now: datetime
    next_step: int | None
    next_cutoff: datetime | None
    steps_decided: int
    units_fresh: int | None
    units_stale: int | None
    units_offline: int | None
    epsilon_left_24h: float | None
    meter_silent: bool | None
    alarms: list[AlarmView]

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _jsonable(asdict(self))
        return out


def _epsilon_left_24h(session: Session, row: LiveSessionRow, now: datetime) -> float | None:
    org = session.get(OrganisationRow, row.organisation_id)
    source = source_repo.get_source(session=session, source_id=row.pv_source_id)
    if org is None or source is None or source.sensitivity_kw is None \
            or org.privacy_budget_epsilon_per_day is None:
        return None
    spends = []
    for r in release_repo.source_spends(session=session, source_id=source.id,
                                        start=now - timedelta(hours=WINDOW_H), end=now):
        spends.append(Spend(r.instant_utc, r.mechanism, float(r.noise_scale_kw)))
    windows = ledger_windows(spends, sensitivity_kw=float(source.sensitivity_kw),
                             delta=float(org.privacy_delta))
    spent = float(windows.epsilon[0]) if windows.epsilon.size else 0.0
    return epsilon_left(float(org.privacy_budget_epsilon_per_day), spent)


def session_status(db: Database, org_id: int, session_id: int, *,
                   wall: datetime | None = None) -> LiveStatusView:
    wall = wall or utcnow()
    with db.read() as session:
        row = _row(session, org_id, session_id)
        clock = session_clock(row)
        now = clock.now(wall)
        status = effective_status(row, now)
        rows = repo.steps_of(session=session, session_id=row.id)
        settled = [r for r in rows if r.status != LiveStepStatus.DECIDING.value]
        decided = [r for r in settled if r.status == LiveStepStatus.DECIDED.value]
        last = decided[-1] if decided else None
        next_k = repo.next_open_k(session=session, session_id=row.id)
        active = status in repo.ACTIVE and next_k < row.steps
        alarms = [AlarmView(a.id, a.k, a.kind, a.building_id, a.detail,
                            a.raised_at)
                  for a in repo.alarms_of(session=session, session_id=row.id, limit=50)]
        return LiveStatusView(
            session_id=row.id, status=status, mode=row.mode, now=now,
            next_step=next_k if active else None,
            next_cutoff=clock.cutoff(next_k, row.cutoff_offset_s) if active else None,
            steps_decided=len(settled),
            units_fresh=None if last is None else last.units_fresh,
            units_stale=None if last is None else last.units_stale,
            units_offline=None if last is None else last.units_offline,
            epsilon_left_24h=_epsilon_left_24h(session, row, now),
            meter_silent=None if last is None else last.meter_silent, alarms=alarms)


@dataclass(frozen=True)
class PublicLiveRelease:
    """What a session's public link shows: the released reference so far (the step
    starts and ``reference_kw``) and public settings only."""

    step_minutes: int
    start_at: datetime
    steps: int
    status: str
    timestamps: list[datetime]
    reference_kw: list[float]
    noise_scale_kw: float
    sensitivity_kw: float
    epsilon_per_day: float | None
    delta: float | None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _jsonable(asdict(self))
        return out


def public_live_release(db: Database, token: str, *, wall: datetime | None = None
                        ) -> PublicLiveRelease:
    """The released reference of the session whose public link holds ``token``
    (NotFoundError otherwise)."""
    wall = wall or utcnow()
    with db.read() as session:
        row = repo.session_by_token_hash(session=session, token_hash=token_hash(token))
        if row is None:
            raise NotFoundError("live release", "of this link")
        clock = session_clock(row)
        released = [(r.k - 1, r.released_reference_kw)
                    for r in repo.steps_of(session=session, session_id=row.id)
                    if r.released_reference_kw is not None]
        p = PRIVACY.decode(row.privacy)
        return PublicLiveRelease(
            step_minutes=row.step_minutes, start_at=clock.t(0), steps=row.steps,
            status=effective_status(row, clock.now(wall)),
            timestamps=[clock.t(k) for k, _ in released],
            reference_kw=[float(v) for _, v in released if v is not None],
            noise_scale_kw=float(_required(p.scale_kw)),
            sensitivity_kw=float(_required(p.sensitivity_kw)),
            epsilon_per_day=None if p.daily_target is None else p.daily_target.epsilon_per_day,
            delta=None if p.daily_target is None else p.daily_target.delta)
