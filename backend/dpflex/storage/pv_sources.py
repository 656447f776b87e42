"""PV source repository: every query on ``pv_sources``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from dpflex.storage.models import PvSourceRow, ReleaseRow

#: the name of the source every organisation starts with
DEFAULT_SOURCE_NAME = "Default"


def create_source(*, session: Session, organisation_id: int, name: str, now: datetime,
                  sensitivity_kw: float | None = None, latitude: float | None = None,
                  longitude: float | None = None, is_default: bool = False) -> PvSourceRow:
    row = PvSourceRow(organisation_id=organisation_id, name=name, sensitivity_kw=sensitivity_kw,
                      latitude=latitude, longitude=longitude, is_default=is_default,
                      created_at=now)
    session.add(row)
    session.flush()
    return row


def get_source(*, session: Session, source_id: int, organisation_id: int | None = None,
               for_update: bool = False) -> PvSourceRow | None:
    """The source, or None; with ``organisation_id`` only if it belongs to it."""
    stmt = select(PvSourceRow).where(PvSourceRow.id == source_id)
    if organisation_id is not None:
        stmt = stmt.where(PvSourceRow.organisation_id == organisation_id)
    if for_update:
        stmt = stmt.with_for_update()
    return session.scalars(stmt).one_or_none()


def get_source_by_name(*, session: Session, organisation_id: int, name: str,
                       for_update: bool = False) -> PvSourceRow | None:
    stmt = select(PvSourceRow).where(PvSourceRow.organisation_id == organisation_id,
                                      PvSourceRow.name == name)
    if for_update:
        stmt = stmt.with_for_update()
    return session.scalars(stmt).one_or_none()


def default_source(*, session: Session, organisation_id: int, now: datetime) -> PvSourceRow:
    """The organisation's default source, created (Delta Q unset) when it has none."""
    row = session.scalars(select(PvSourceRow).where(
        PvSourceRow.organisation_id == organisation_id, PvSourceRow.is_default)).first()
    if row is not None:
        return row
    return create_source(session=session, organisation_id=organisation_id,
                         name=DEFAULT_SOURCE_NAME, now=now, is_default=True)


def list_sources(*, session: Session, organisation_id: int) -> list[PvSourceRow]:
    stmt = (select(PvSourceRow).where(PvSourceRow.organisation_id == organisation_id)
            .order_by(PvSourceRow.id))
    return list(session.scalars(stmt))


def update_source(*, session: Session, source_id: int, values: dict[str, Any]) -> None:
    session.execute(update(PvSourceRow).where(PvSourceRow.id == source_id).values(**values)
                    .execution_options(synchronize_session=False))


def release_count(*, session: Session, source_id: int) -> int:
    """How many releases (revoked ones too) spent on the source's ledger."""
    return int(session.scalar(select(func.count()).select_from(ReleaseRow)
                              .where(ReleaseRow.pv_source_id == source_id)) or 0)
