"""Shared set-up of the live-session storage, service and worker tests: an organisation
with a user, a stored fleet, a PV source with its Delta Q and a budget, and a session on
a simulated clock whose wall instants the tests hand in (nothing sleeps)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import event, func, select

from dpflex.services import accounts
from dpflex.services import live_sessions as live
from dpflex.services.live_sessions import BuildingReading, MeterReading
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import releases as release_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from service_support import small_fleet

PASSWORD = "a long enough password"
#: the wall instant the tests' sessions are created at
WALL0 = datetime(2026, 7, 1, 10, 0, 7, tzinfo=UTC)
#: t_0 of the tests' sessions (session time)
START = datetime(2024, 7, 1, 12, 0, tzinfo=UTC)
STEP_MINUTES = 10
#: wall seconds per session step at the tests' speed (60: one 10-minute step per 10 s)
SPEED = 60.0
WALL_PER_STEP_S = STEP_MINUTES * 60 / SPEED


@dataclass(frozen=True)
class Org:
    org_id: int
    user_id: int
    fleet_id: int
    source_id: int
    building_ids: list[str]


def make_org(db: Database, *, n: int = 4, budget: float | None = 1000.0,
             sensitivity_kw: float | None = 1.0, email: str = "op@live.example",
             location: tuple[float, float] | None = None) -> Org:
    user, _ = accounts.create_user(db, organisation=f"Org {email}", email=email,
                                   role="admin", password=PASSWORD, actor_name="setup")
    fleet = small_fleet(n)
    with db.write() as session:
        row = fleet_repo.create_fleet(session=session, organisation_id=user.organisation_id,
                                      name="live fleet", fleet=fleet, sha256="0" * 64,
                                      now=utcnow())
        source = source_repo.create_source(session=session,
                                           organisation_id=user.organisation_id,
                                           name="meter", now=utcnow(),
                                           sensitivity_kw=sensitivity_kw,
                                           latitude=None if location is None else location[0],
                                           longitude=None if location is None else location[1])
        release_repo.set_budget(session=session, organisation_id=user.organisation_id,
                                epsilon_per_day=budget, delta=1e-6)
        fleet_id, source_id = row.id, source.id
    return Org(user.organisation_id, user.id, fleet_id, source_id, list(fleet.building_id))


def request(org: Org, **extra: Any) -> live.LiveSessionRequest:
    values: dict[str, Any] = {
        "fleet_id": org.fleet_id, "pv_source_id": org.source_id, "epsilon_per_day": 50.0,
        "control": {"controller": "greedy", "forecast": "persistence", "horizon_steps": 3},
        "step_minutes": STEP_MINUTES, "start_at": START, "steps": 12, "speed": SPEED,
        "mode": "dispatch", "seed": 11,
    }
    values.update(extra)
    return live.LiveSessionRequest(**values)


def create(db: Database, org: Org, **extra: Any) -> live.LiveSessionView:
    return live.create_session(db, org.org_id, org.user_id, request(org, **extra), wall=WALL0)


def wall_at(session_instant: datetime) -> datetime:
    """The wall instant at which the tests' clock shows ``session_instant``."""
    return WALL0 + (session_instant - START) / SPEED


def t(k: int) -> datetime:
    return START + timedelta(minutes=STEP_MINUTES * k)


def count(db: Database, row: type, **where: Any) -> int:
    with db.read() as session:
        stmt = select(func.count()).select_from(row)
        for name, value in where.items():
            stmt = stmt.where(getattr(row, name) == value)
        return int(session.scalar(stmt) or 0)


ON_TIME_S = 1.0
"""Telemetry arrives this long after t_k (before the cut-off at t_k + 30 s)."""
DECIDE_S = 31.0
"""The worker looks this long after t_k (just past the cut-off)."""


def feed(database, org: Org, sid: int, k: int, *, temp_c: float = 23.0, meter: bool = True,
         buildings: list[str] | None = None, after_s: float = ON_TIME_S) -> None:
    """The readings valid at t_k and the meter's row of step k-1, arriving ``after_s``
    after t_k."""
    ids = org.building_ids if buildings is None else buildings
    live.ingest_telemetry(
        database, org.org_id, sid,
        [MeterReading(t(k - 1), 40.0 + k, 30.0, 700.0)] if meter and k > 0 else [],
        [BuildingReading(b, t(k), temp_c + 0.1 * i + 0.2 * k, 1) for i, b in enumerate(ids)],
        wall=wall_at(t(k) + timedelta(seconds=after_s)))


def decide_at(k: int, after_s: float = DECIDE_S):
    return wall_at(t(k) + timedelta(seconds=after_s))


def readings_query_plan(db: Any, run: Callable[[], object]) -> str:
    """SQLite's EXPLAIN QUERY PLAN of the one statement on live_building_readings that
    ``run()`` executes (asserted to be exactly one)."""
    seen: list[tuple[str, Any]] = []

    def record(conn, cursor, statement, parameters, context, executemany):  # noqa: PLR0913
        if "FROM live_building_readings" in statement:
            seen.append((statement, parameters))

    event.listen(db.engine, "before_cursor_execute", record)
    try:
        run()
    finally:
        event.remove(db.engine, "before_cursor_execute", record)
    assert len(seen) == 1, seen
    statement, parameters = seen[0]
    with db.engine.connect() as conn:
        return " ".join(str(row[-1]) for row in conn.exec_driver_sql(
            f"EXPLAIN QUERY PLAN {statement}", parameters))
