"""Live session repository: every query on ``live_sessions``, ``live_building_readings``,
``live_meter_readings``, ``live_steps``, ``live_commands`` and ``live_alarms``
(docs/live.md).

Steps are claimed by inserting their row (unique on session and k) with a lease; a step
whose lease expired is taken over by one conditional ``UPDATE``; its decision is written
by a conditional ``UPDATE ... WHERE status = 'deciding' AND lease_owner = :me AND
lease_expires_at >= :now``, so a worker that lost its lease cannot write (the caller rolls
the whole transaction back when it returns False).

The decision's inputs are queries on ``recorded_at <= cut-off``, so what arrives after
the cut-off never changes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from sqlalchemy import CursorResult, delete, func, insert, select, update
from sqlalchemy.orm import Session

from dpflex.storage.codec import decode_array, decode_strings, encode_array, encode_strings
from dpflex.storage.models import (
    LiveAlarmRow,
    LiveBuildingReadingRow,
    LiveCommandRow,
    LiveMeterReadingRow,
    LiveSessionRow,
    LiveSessionStatus,
    LiveStepRow,
    LiveStepStatus,
)

ACTIVE = (LiveSessionStatus.SCHEDULED.value, LiveSessionStatus.RUNNING.value)
UNIT_STATUS_CODES = ("fresh", "stale", "offline")
"""``live_steps.unit_status`` codes: index 0, 1, 2."""


def _rowcount(result: Any) -> int:
    return int(cast(CursorResult[Any], result).rowcount or 0)


# --- sessions -----------------------------------------------------------------------


def create_session(*, session: Session, values: dict[str, Any], building_ids: Sequence[str],
                   noise_kw: npt.ArrayLike, public: npt.ArrayLike) -> LiveSessionRow:
    row = LiveSessionRow(**values, building_ids=encode_strings(building_ids),
                         noise_kw=encode_array(noise_kw, "float64"),
                         public_steps=encode_array(np.asarray(public, dtype=np.int8), "int8"))
    session.add(row)
    session.flush()
    return row


def get_session(*, session: Session, session_id: int, organisation_id: int | None = None,
                for_update: bool = False) -> LiveSessionRow | None:
    stmt = select(LiveSessionRow).where(LiveSessionRow.id == session_id)
    if organisation_id is not None:
        stmt = stmt.where(LiveSessionRow.organisation_id == organisation_id)
    if for_update:
        stmt = stmt.with_for_update()
    return session.scalars(stmt).one_or_none()


def list_sessions(*, session: Session, organisation_id: int) -> list[LiveSessionRow]:
    stmt = (select(LiveSessionRow).where(LiveSessionRow.organisation_id == organisation_id)
            .order_by(LiveSessionRow.id.desc()))
    return list(session.scalars(stmt))


def active_session_ids(*, session: Session) -> list[int]:
    """Sessions a worker may have to decide a step of (scheduled or running)."""
    stmt = (select(LiveSessionRow.id).where(LiveSessionRow.status.in_(ACTIVE))
            .order_by(LiveSessionRow.id))
    return [int(i) for i in session.scalars(stmt)]


def active_session_ids_of_fleet(*, session: Session, fleet_id: int) -> list[int]:
    """The scheduled or running sessions that operate the fleet."""
    stmt = (select(LiveSessionRow.id).where(LiveSessionRow.status.in_(ACTIVE),
                                            LiveSessionRow.fleet_id == fleet_id)
            .order_by(LiveSessionRow.id))
    return [int(i) for i in session.scalars(stmt)]


def session_by_token_hash(*, session: Session, token_hash: str) -> LiveSessionRow | None:
    return session.scalars(select(LiveSessionRow).where(
        LiveSessionRow.public_token_hash == token_hash)).one_or_none()


def set_status(*, session: Session, session_id: int, status: str, now: datetime,
               from_statuses: Sequence[str] = ACTIVE, error: dict[str, Any] | None = None
               ) -> bool:
    """Move the session to ``status`` from one of ``from_statuses``; False when it was
    in none of them."""
    values: dict[str, Any] = {"status": status}
    if status not in ACTIVE:
        values["stopped_at"] = now
    if error is not None:
        values["error"] = error
    result = session.execute(
        update(LiveSessionRow)
        .where(LiveSessionRow.id == session_id, LiveSessionRow.status.in_(list(from_statuses)))
        .values(**values).execution_options(synchronize_session=False))
    return _rowcount(result) == 1


def set_calendar(*, session: Session, session_id: int, start_at: datetime,
                 privacy: dict[str, Any], accounting: dict[str, Any], noise_kw: npt.ArrayLike,
                 public: npt.ArrayLike) -> bool:
    """Move a scheduled session's t_0 to ``start_at`` with the privacy, accounting, noise
    and public steps drawn for that calendar; False when it is no longer scheduled or has
    a step."""
    has_step = select(LiveStepRow.id).where(LiveStepRow.session_id == session_id).exists()
    result = session.execute(
        update(LiveSessionRow)
        .where(LiveSessionRow.id == session_id,
               LiveSessionRow.status == LiveSessionStatus.SCHEDULED.value, ~has_step)
        .values(start_at=start_at, privacy=privacy, accounting=accounting,
                noise_kw=encode_array(noise_kw, "float64"),
                public_steps=encode_array(np.asarray(public, dtype=np.int8), "int8"))
        .execution_options(synchronize_session=False))
    return _rowcount(result) == 1


def set_mode(*, session: Session, session_id: int, mode: str) -> None:
    session.execute(update(LiveSessionRow).where(LiveSessionRow.id == session_id)
                    .values(mode=mode).execution_options(synchronize_session=False))


def delete_session(*, session: Session, session_id: int) -> None:
    for table in (LiveCommandRow, LiveAlarmRow, LiveStepRow, LiveMeterReadingRow,
                  LiveBuildingReadingRow):
        session.execute(delete(table).where(table.session_id == session_id))
    session.execute(delete(LiveSessionRow).where(LiveSessionRow.id == session_id))


def building_ids(row: LiveSessionRow) -> list[str]:
    return decode_strings(row.building_ids)


def noise_kw(row: LiveSessionRow) -> npt.NDArray[np.float64]:
    return cast(npt.NDArray[np.float64], decode_array(row.noise_kw, "float64", (row.steps,)))


def public_steps(row: LiveSessionRow) -> npt.NDArray[np.bool_]:
    return decode_array(row.public_steps, "int8", (row.steps,)).astype(bool)


# --- telemetry ----------------------------------------------------------------------


def readings_at_statement(session_id: int, buildings: Sequence[str],
                          instants: Sequence[datetime]) -> Any:
    """The readings of ``buildings`` valid at any of ``instants``: equalities and IN lists
    on the columns of the unique (session, building, valid_at) index, which a database
    seeks key by key (a row-value IN of (building, valid_at) pairs made SQLite walk every
    reading of the session instead, for each chunk of keys)."""
    return select(LiveBuildingReadingRow).where(
        LiveBuildingReadingRow.session_id == session_id,
        LiveBuildingReadingRow.building_id.in_(list(buildings)),
        LiveBuildingReadingRow.valid_at.in_(list(instants)))


def building_readings_at(*, session: Session, session_id: int,
                         keys: Sequence[tuple[str, datetime]]
                         ) -> dict[tuple[str, datetime], LiveBuildingReadingRow]:
    """The stored readings of these (building, valid_at) keys."""
    out: dict[tuple[str, datetime], LiveBuildingReadingRow] = {}
    wanted = set(keys)
    chunk = 500
    ordered = sorted(wanted)
    for i in range(0, len(ordered), chunk):
        part = ordered[i:i + chunk]
        stmt = readings_at_statement(session_id, sorted({b for b, _ in part}),
                                     sorted({t for _, t in part}))
        for r in session.scalars(stmt):
            if (r.building_id, r.valid_at) in wanted:  # the IN lists' cross product holds more
                out[(r.building_id, r.valid_at)] = r
    return out


def meter_readings_at(*, session: Session, session_id: int, instants: Sequence[datetime]
                      ) -> dict[datetime, LiveMeterReadingRow]:
    if not instants:
        return {}
    stmt = select(LiveMeterReadingRow).where(LiveMeterReadingRow.session_id == session_id,
                                             LiveMeterReadingRow.valid_at.in_(list(instants)))
    out: dict[datetime, LiveMeterReadingRow] = {}
    for r in session.scalars(stmt):
        out[r.valid_at] = r
    return out


def add_building_readings(*, session: Session, rows: list[dict[str, Any]]) -> None:
    if rows:
        session.execute(insert(LiveBuildingReadingRow), rows)


def add_meter_readings(*, session: Session, rows: list[dict[str, Any]]) -> None:
    if rows:
        session.execute(insert(LiveMeterReadingRow), rows)


@dataclass(frozen=True)
class MeterRow:
    """One stored meter row: its step, when it was recorded, its means."""

    k: int
    recorded_at: datetime
    pv_kw: float
    temp_outdoor_c: float
    ghi_w_m2: float


def meter_rows(*, session: Session, session_id: int, start_at: datetime, step: timedelta,
               before_k: int) -> list[MeterRow]:
    """The meter's rows of steps 0 .. before_k - 1, whenever they were recorded."""
    stmt = (select(LiveMeterReadingRow)
            .where(LiveMeterReadingRow.session_id == session_id,
                   LiveMeterReadingRow.valid_at < start_at + before_k * step)
            .order_by(LiveMeterReadingRow.valid_at))
    out = []
    for r in session.scalars(stmt):
        k = round((r.valid_at - start_at) / step)
        if k >= 0:
            out.append(MeterRow(k, r.recorded_at, float(r.pv_kw), float(r.temp_outdoor_c),
                                float(r.ghi_w_m2)))
    return out


@dataclass(frozen=True)
class LastReading:
    """A building's latest reading valid at or before t_k among those recorded by the
    cut-off."""

    valid_at: datetime
    temp_indoor_c: float
    hvac_on: int | None


def last_building_readings(*, session: Session, session_id: int, valid_until: datetime,
                           valid_from: datetime, cutoff: datetime) -> dict[str, LastReading]:
    """Per building, its last reading with ``valid_from <= valid_at <= valid_until``
    recorded at or before ``cutoff``."""
    stmt = (select(LiveBuildingReadingRow.building_id, LiveBuildingReadingRow.valid_at,
                   LiveBuildingReadingRow.temp_indoor_c, LiveBuildingReadingRow.hvac_on)
            .where(LiveBuildingReadingRow.session_id == session_id,
                   LiveBuildingReadingRow.recorded_at <= cutoff,
                   LiveBuildingReadingRow.valid_at <= valid_until,
                   LiveBuildingReadingRow.valid_at >= valid_from)
            .order_by(LiveBuildingReadingRow.valid_at))
    out: dict[str, LastReading] = {}
    for building, valid_at, temp, hvac in session.execute(stmt):
        out[str(building)] = LastReading(valid_at, float(temp), None if hvac is None else int(hvac))
    return out


# --- steps --------------------------------------------------------------------------


def insert_step(  # noqa: PLR0913  keyword-only, the row's columns
        *, session: Session, session_id: int, k: int, status: str, owner: str | None,
        now: datetime, lease_s: float, cutoff_at: datetime,
        values: dict[str, Any] | None = None) -> LiveStepRow:
    """Insert step k's row (raises IntegrityError when it exists: someone claimed it)."""
    leased = status == LiveStepStatus.DECIDING.value
    row = LiveStepRow(session_id=session_id, k=k, status=status,
                      lease_owner=owner if leased else None,
                      lease_expires_at=now + timedelta(seconds=lease_s) if leased else None,
                      attempts=1, claimed_at=now, cutoff_at=cutoff_at, **(values or {}))
    session.add(row)
    session.flush()
    return row


def take_over_step(*, session: Session, session_id: int, k: int, owner: str, now: datetime,
                   lease_s: float) -> bool:
    """Claim step k whose lease expired (one more attempt); False when it is decided,
    or its lease still runs."""
    result = session.execute(
        update(LiveStepRow)
        .where(LiveStepRow.session_id == session_id, LiveStepRow.k == k,
               LiveStepRow.status == LiveStepStatus.DECIDING.value,
               LiveStepRow.lease_expires_at < now)
        .values(lease_owner=owner, lease_expires_at=now + timedelta(seconds=lease_s),
                attempts=LiveStepRow.attempts + 1, claimed_at=now)
        .execution_options(synchronize_session=False))
    return _rowcount(result) == 1


def finish_step(*, session: Session, session_id: int, k: int, owner: str, now: datetime,
                values: dict[str, Any]) -> bool:
    """Write the outcome of step k (``values`` holds its new ``status``) while ``owner``
    holds its lease at ``now``; False when it does not (the caller rolls back)."""
    result = session.execute(
        update(LiveStepRow)
        .where(LiveStepRow.session_id == session_id, LiveStepRow.k == k,
               LiveStepRow.status == LiveStepStatus.DECIDING.value,
               LiveStepRow.lease_owner == owner, LiveStepRow.lease_expires_at >= now)
        .values(lease_expires_at=None, **values)
        .execution_options(synchronize_session=False))
    return _rowcount(result) == 1


def get_step(*, session: Session, session_id: int, k: int) -> LiveStepRow | None:
    return session.scalars(select(LiveStepRow).where(
        LiveStepRow.session_id == session_id, LiveStepRow.k == k)).one_or_none()


def steps_of(*, session: Session, session_id: int, since_k: int = 0,
             before_k: int | None = None) -> list[LiveStepRow]:
    stmt = (select(LiveStepRow).where(LiveStepRow.session_id == session_id,
                                      LiveStepRow.k >= since_k)
            .order_by(LiveStepRow.k))
    if before_k is not None:
        stmt = stmt.where(LiveStepRow.k < before_k)
    return list(session.scalars(stmt))


def next_open_k(*, session: Session, session_id: int) -> int:
    """The first step with no row, or a row still being decided."""
    done = (select(LiveStepRow.k).where(LiveStepRow.session_id == session_id,
                                        LiveStepRow.status != LiveStepStatus.DECIDING.value)
            .order_by(LiveStepRow.k))
    deciding = session.scalar(select(func.min(LiveStepRow.k)).where(
        LiveStepRow.session_id == session_id,
        LiveStepRow.status == LiveStepStatus.DECIDING.value))
    k = 0
    for d in session.scalars(done):
        if d != k:
            break
        k += 1
    return k if deciding is None else min(k, int(deciding))


def step_hvac_on(row: LiveStepRow, n: int) -> npt.NDArray[np.int8] | None:
    if row.hvac_on is None:
        return None
    return cast(npt.NDArray[np.int8], decode_array(row.hvac_on, "int8", (n,)))


def step_floats(blob: bytes | None, shape: tuple[int, ...]) -> npt.NDArray[np.float64] | None:
    if blob is None:
        return None
    return cast(npt.NDArray[np.float64], decode_array(blob, "float64", shape))


def step_unit_status(row: LiveStepRow, n: int) -> npt.NDArray[np.int8] | None:
    if row.unit_status is None:
        return None
    return cast(npt.NDArray[np.int8], decode_array(row.unit_status, "int8", (n,)))


# --- commands and alarms --------------------------------------------------------------


def add_commands(*, session: Session, rows: list[dict[str, Any]]) -> None:
    if rows:
        session.execute(insert(LiveCommandRow), rows)


def commands_since(*, session: Session, session_id: int, since: int, limit: int
                   ) -> list[LiveCommandRow]:
    stmt = (select(LiveCommandRow).where(LiveCommandRow.session_id == session_id,
                                         LiveCommandRow.seq > since)
            .order_by(LiveCommandRow.seq).limit(limit))
    return list(session.scalars(stmt))


def count_commands(*, session: Session, session_id: int, k: int | None = None) -> int:
    stmt = select(func.count()).select_from(LiveCommandRow).where(
        LiveCommandRow.session_id == session_id)
    if k is not None:
        stmt = stmt.where(LiveCommandRow.k == k)
    return int(session.scalar(stmt) or 0)


def add_alarms(*, session: Session, rows: list[dict[str, Any]]) -> None:
    if rows:
        session.execute(insert(LiveAlarmRow), rows)


def alarms_of(*, session: Session, session_id: int, limit: int = 200) -> list[LiveAlarmRow]:
    """The session's latest alarms, newest first."""
    stmt = (select(LiveAlarmRow).where(LiveAlarmRow.session_id == session_id)
            .order_by(LiveAlarmRow.id.desc()).limit(limit))
    return list(session.scalars(stmt))


def encode_step_arrays(*, plan: npt.ArrayLike | None, temp_estimated_c: npt.ArrayLike,
                       hvac_on: npt.ArrayLike, unit_status: npt.ArrayLike) -> dict[str, Any]:
    """The step's blobs as :class:`LiveStepRow` stores them."""
    plan_arr = None if plan is None else np.asarray(plan, dtype=np.float64)
    return {
        "plan": None if plan_arr is None else encode_array(plan_arr, "float64"),
        "plan_horizon_steps": None if plan_arr is None else int(plan_arr.shape[-1]),
        "temp_estimated_c": encode_array(temp_estimated_c, "float64"),
        "hvac_on": encode_array(hvac_on, "int8"),
        "unit_status": encode_array(unit_status, "int8"),
    }
