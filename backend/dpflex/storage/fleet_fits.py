"""Fleet fit repository: every query on ``fleet_fits``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import CursorResult, select, update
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


def _rowcount(result: Any) -> int:
    return int(cast(CursorResult[Any], result).rowcount)


def claim_fit(*, session: Session, fit_id: int, owner: str, now: datetime,
              lease_s: float) -> bool:
    """Queued -> running under ``owner``'s lease (until ``now + lease_s``), one more
    attempt; False when another worker has it (or it is no longer queued)."""
    result = session.execute(
        update(FleetFitRow).where(FleetFitRow.id == fit_id,
                                  FleetFitRow.status == RunStatus.QUEUED.value)
        .values(status=RunStatus.RUNNING.value, lease_owner=owner,
                lease_expires_at=now + timedelta(seconds=lease_s),
                attempts=FleetFitRow.attempts + 1)
        .execution_options(synchronize_session=False))
    return _rowcount(result) == 1


def renew_lease(*, session: Session, fit_id: int, owner: str, now: datetime,
                lease_s: float) -> bool:
    """Extend ``owner``'s lease; False when the fit is no longer running under it."""
    result = session.execute(
        update(FleetFitRow).where(FleetFitRow.id == fit_id,
                                  FleetFitRow.status == RunStatus.RUNNING.value,
                                  FleetFitRow.lease_owner == owner)
        .values(lease_expires_at=now + timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False))
    return _rowcount(result) == 1


def queued_fit_ids(*, session: Session, created_before: datetime) -> list[int]:
    """Queued fits created before ``created_before``, oldest first."""
    return [int(i) for i in session.scalars(
        select(FleetFitRow.id).where(FleetFitRow.status == RunStatus.QUEUED.value,
                                     FleetFitRow.created_at < created_before)
        .order_by(FleetFitRow.id))]


@dataclass(frozen=True)
class FitReapReport:
    requeued: list[int]
    failed: list[int]


def reap_stale_fits(*, session: Session, now: datetime, max_attempts: int,
                    owner_is_dead: Callable[[str], bool] = lambda _owner: False
                    ) -> FitReapReport:
    """Running fits whose worker stopped (lease expired, or ``owner_is_dead(owner)``) go
    back to ``queued``, or fail (``WorkerLostError``, saying why) once they have used
    ``max_attempts`` attempts."""
    running = session.execute(
        select(FleetFitRow.id, FleetFitRow.lease_owner, FleetFitRow.lease_expires_at,
               FleetFitRow.attempts)
        .where(FleetFitRow.status == RunStatus.RUNNING.value)).all()
    requeued: list[int] = []
    failed: list[int] = []
    for fit_id, owner, expires, attempts in running:
        expired = expires is None or expires < now
        if not (expired or (owner is not None and owner_is_dead(owner))):
            continue
        guard = [FleetFitRow.id == fit_id, FleetFitRow.status == RunStatus.RUNNING.value,
                 FleetFitRow.lease_owner == owner if owner is not None
                 else FleetFitRow.lease_owner.is_(None)]
        values: dict[str, Any]
        if attempts >= max_attempts:
            values = {"status": RunStatus.FAILED.value, "finished_at": now,
                      "lease_owner": None, "lease_expires_at": None, "telemetry": None,
                      "error": {"error": "WorkerLostError",
                                "detail": f"the worker fitting this fleet stopped {attempts} "
                                f"times (max_attempts = {max_attempts}); last owner {owner}"}}
            target = failed
        else:
            values = {"status": RunStatus.QUEUED.value, "lease_owner": None,
                      "lease_expires_at": None, "progress_done": 0}
            target = requeued
        result = session.execute(update(FleetFitRow).where(*guard).values(**values)
                                 .execution_options(synchronize_session=False))
        if _rowcount(result) == 1:
            target.append(int(fit_id))
    return FitReapReport(requeued, failed)


def set_progress(*, session: Session, fit_id: int, done: int) -> None:
    session.execute(update(FleetFitRow).where(FleetFitRow.id == fit_id)
                    .values(progress_done=done))


def finish_fit(*, session: Session, fit_id: int, status: str, now: datetime,
               owner: str, report: dict[str, Any] | None = None,
               error: dict[str, Any] | None = None, fleet_id: int | None = None) -> bool:
    """Record how the job ended, if it still runs under ``owner``'s lease (False: the
    reaper gave it to another worker, or failed it); the telemetry is dropped."""
    result = session.execute(
        update(FleetFitRow).where(FleetFitRow.id == fit_id,
                                  FleetFitRow.status == RunStatus.RUNNING.value,
                                  FleetFitRow.lease_owner == owner)
        .values(status=status, report=report, error=error, fleet_id=fleet_id,
                finished_at=now, telemetry=None, lease_owner=None, lease_expires_at=None)
        .execution_options(synchronize_session=False))
    return _rowcount(result) == 1
