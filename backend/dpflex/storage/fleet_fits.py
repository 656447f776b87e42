"""Fleet fit repository: every query on ``fleet_fits``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from dpflex.storage.models import FleetFitRow, RunStatus


def create_fit(  # noqa: PLR0913  one keyword per column of the new row
        *, session: Session, organisation_id: int, name: str, file_name: str | None,
               sha256: str, telemetry: bytes, profile_id: int, options: dict[str, Any],
               buildings: int, now: datetime) -> FleetFitRow:
    """Insert a queued fit job."""
    row = FleetFitRow(organisation_id=organisation_id, name=name, file_name=file_name,
                      sha256=sha256, telemetry=telemetry, profile_id=profile_id,
                      options=options, status=RunStatus.QUEUED.value, progress_done=0,
                      progress_total=buildings, created_at=now)
    session.add(row)
    session.flush()
    return row


def get_fit(*, session: Session, fit_id: int, organisation_id: int | None = None
            ) -> FleetFitRow | None:
    stmt = select(FleetFitRow).where(FleetFitRow.id == fit_id)
    if organisation_id is not None:
        stmt = stmt.where(FleetFitRow.organisation_id == organisation_id)
    return session.scalars(stmt).one_or_none()


def claim_fit(*, session: Session, fit_id: int) -> bool:
    """Queued -> running; False when another worker has it (or it is no longer queued)."""
    result = session.execute(
        update(FleetFitRow).where(FleetFitRow.id == fit_id,
                                  FleetFitRow.status == RunStatus.QUEUED.value)
        .values(status=RunStatus.RUNNING.value))
    return bool(getattr(result, "rowcount", 0) == 1)


def set_progress(*, session: Session, fit_id: int, done: int) -> None:
    session.execute(update(FleetFitRow).where(FleetFitRow.id == fit_id)
                    .values(progress_done=done))


def finish_fit(*, session: Session, fit_id: int, status: str, now: datetime,
               report: dict[str, Any] | None = None, error: dict[str, Any] | None = None,
               fleet_id: int | None = None) -> None:
    """Record how the job ended; the telemetry is dropped."""
    session.execute(update(FleetFitRow).where(FleetFitRow.id == fit_id).values(
        status=status, report=report, error=error, fleet_id=fleet_id, finished_at=now,
        telemetry=None))
