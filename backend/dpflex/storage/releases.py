"""Release and privacy-ledger repository: every query on ``releases`` and
``privacy_ledgers``, and on the organisation's budget columns.

The budget check and the spend of a release must see every earlier spend of the same
ledger: :func:`lock_organisation` takes the organisation's row ``FOR UPDATE``
(PostgreSQL; on SQLite every write transaction already holds the database's write lock
from ``BEGIN IMMEDIATE``), so two releases of one organisation's data are checked and
written one after the other.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from dpflex.storage.models import OrganisationRow, PrivacyLedgerRow, ReleaseRow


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


def find_ledger(
    *, session: Session, organisation_id: int, data_fingerprint: str, for_update: bool = False
) -> PrivacyLedgerRow | None:
    stmt = select(PrivacyLedgerRow).where(
        PrivacyLedgerRow.organisation_id == organisation_id,
        PrivacyLedgerRow.data_fingerprint == data_fingerprint,
    )
    if for_update:
        stmt = stmt.with_for_update()
    return session.scalars(stmt).one_or_none()


def get_or_create_ledger(
    *, session: Session, organisation_id: int, data_fingerprint: str, now: datetime
) -> PrivacyLedgerRow:
    """The ledger of this data, created when new (call with the organisation locked, so
    two first releases cannot both create it)."""
    row = find_ledger(
        session=session,
        organisation_id=organisation_id,
        data_fingerprint=data_fingerprint,
        for_update=True,
    )
    if row is not None:
        return row
    row = PrivacyLedgerRow(
        organisation_id=organisation_id, data_fingerprint=data_fingerprint, created_at=now
    )
    session.add(row)
    session.flush()
    return row


def ledger_releases(*, session: Session, ledger_id: int) -> list[ReleaseRow]:
    """Every release on the ledger, revoked ones too (their epsilon stays spent)."""
    stmt = select(ReleaseRow).where(ReleaseRow.ledger_id == ledger_id).order_by(ReleaseRow.id)
    return list(session.scalars(stmt))


def list_ledgers(*, session: Session, organisation_id: int) -> list[PrivacyLedgerRow]:
    stmt = (
        select(PrivacyLedgerRow)
        .where(PrivacyLedgerRow.organisation_id == organisation_id)
        .order_by(PrivacyLedgerRow.id)
    )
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
