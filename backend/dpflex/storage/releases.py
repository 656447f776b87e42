"""Release and privacy-ledger repository: every query on ``releases`` and
``privacy_spends`` (one row per PV source, instant and run), and on the organisation's
budget columns.

The budget check and the spend of a release must see every earlier spend of the same
source: :func:`lock_organisation` takes the organisation's row ``FOR UPDATE``
(PostgreSQL; on SQLite every write transaction already holds the database's write lock
from ``BEGIN IMMEDIATE``), so two releases of one organisation's sources are checked
and written one after the other.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import insert, select, update
from sqlalchemy.orm import Session

from dpflex.storage.models import OrganisationRow, PrivacySpendRow, ReleaseRow


def lock_organisation(*, session: Session, organisation_id: int) -> OrganisationRow | None:
    """The organisation's row, locked until the end of the transaction."""
    stmt = select(OrganisationRow).where(OrganisationRow.id == organisation_id).with_for_update()
    return session.scalars(stmt).one_or_none()


def set_budget(
    *, session: Session, organisation_id: int, epsilon_per_day: float | None, delta: float
) -> None:
    session.execute(
        update(OrganisationRow)
        .where(OrganisationRow.id == organisation_id)
        .values(privacy_budget_epsilon_per_day=epsilon_per_day, privacy_delta=delta)
        .execution_options(synchronize_session=False)
    )


def source_spends(*, session: Session, source_id: int, start: datetime, end: datetime
                  ) -> list[PrivacySpendRow]:
    """The source's spends at instants in [start, end), in instant order (revoked
    releases' too: what was published stays spent)."""
    stmt = (select(PrivacySpendRow)
            .where(PrivacySpendRow.source_id == source_id,
                   PrivacySpendRow.instant_utc >= start, PrivacySpendRow.instant_utc < end)
            .order_by(PrivacySpendRow.instant_utc, PrivacySpendRow.id))
    return list(session.scalars(stmt))


def all_source_spends(*, session: Session, source_id: int) -> list[PrivacySpendRow]:
    stmt = (select(PrivacySpendRow).where(PrivacySpendRow.source_id == source_id)
            .order_by(PrivacySpendRow.instant_utc, PrivacySpendRow.id))
    return list(session.scalars(stmt))


def add_spends(*, session: Session, rows: list[dict[str, Any]]) -> None:
    if rows:
        session.execute(insert(PrivacySpendRow), rows)


def source_releases(*, session: Session, source_id: int) -> list[ReleaseRow]:
    """Every release on the source's ledger, revoked ones too."""
    stmt = (select(ReleaseRow).where(ReleaseRow.pv_source_id == source_id)
            .order_by(ReleaseRow.id))
    return list(session.scalars(stmt))


def create_release(*, session: Session, values: dict[str, Any]) -> ReleaseRow:
    row = ReleaseRow(**values)
    session.add(row)
    session.flush()
    return row


def get_release(*, session: Session, release_id: int, organisation_id: int) -> ReleaseRow | None:
    return session.scalars(
        select(ReleaseRow).where(
            ReleaseRow.id == release_id, ReleaseRow.organisation_id == organisation_id
        )
    ).one_or_none()


def list_releases(
    *, session: Session, organisation_id: int, limit: int, offset: int, run_id: int | None = None
) -> list[ReleaseRow]:
    """The organisation's releases, newest first."""
    stmt = (
        select(ReleaseRow)
        .where(ReleaseRow.organisation_id == organisation_id)
        .order_by(ReleaseRow.id.desc())
        .limit(limit)
        .offset(offset)
    )
    if run_id is not None:
        stmt = stmt.where(ReleaseRow.run_id == run_id)
    return list(session.scalars(stmt))


def active_release_by_token_hash(*, session: Session, token_hash: str) -> ReleaseRow | None:
    """The release whose link has this token hash, unless it was revoked."""
    return session.scalars(
        select(ReleaseRow).where(
            ReleaseRow.token_hash == token_hash, ReleaseRow.revoked_at.is_(None)
        )
    ).one_or_none()


def revoke_release(*, session: Session, release_id: int, now: datetime) -> bool:
    """End the release's public link; False when it already was."""
    result = session.execute(
        update(ReleaseRow)
        .where(ReleaseRow.id == release_id, ReleaseRow.revoked_at.is_(None))
        .values(revoked_at=now)
        .execution_options(synchronize_session=False)
    )
    return bool(getattr(result, "rowcount", 0))
