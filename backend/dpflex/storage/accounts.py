"""Organisation and user repository: every query on ``organisations`` and ``users``."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from dpflex.storage.models import OrganisationRow, UserRow
from dpflex.storage.pv_sources import default_source


def normalise_email(email: str) -> str:
    return email.strip().lower()


def get_organisation_by_name(*, session: Session, name: str) -> OrganisationRow | None:
    return session.scalars(
        select(OrganisationRow).where(OrganisationRow.name == name)).one_or_none()


def get_organisation(*, session: Session, organisation_id: int) -> OrganisationRow | None:
    return session.get(OrganisationRow, organisation_id)


def get_or_create_organisation(*, session: Session, name: str, now: datetime
                               ) -> tuple[OrganisationRow, bool]:
    """The organisation called ``name``, created when new with its default PV source
    (returns it and whether it was created)."""
    row = get_organisation_by_name(session=session, name=name)
    if row is not None:
        return row, False
    row = OrganisationRow(name=name, created_at=now)
    session.add(row)
    session.flush()
    default_source(session=session, organisation_id=row.id, now=now)
    return row, True


def create_user(*, session: Session, organisation_id: int, email: str, role: str,
                password_hash: str | None, now: datetime) -> UserRow:
    row = UserRow(organisation_id=organisation_id, email=normalise_email(email), role=role,
                  password_hash=password_hash,
                  password_changed_at=now if password_hash is not None else None,
                  created_at=now)
    session.add(row)
    session.flush()
    return row


def get_user(*, session: Session, user_id: int, organisation_id: int | None = None
             ) -> UserRow | None:
    stmt = select(UserRow).where(UserRow.id == user_id)
    if organisation_id is not None:
        stmt = stmt.where(UserRow.organisation_id == organisation_id)
    return session.scalars(stmt).one_or_none()


def get_user_by_email(*, session: Session, email: str) -> UserRow | None:
    return session.scalars(
        select(UserRow).where(UserRow.email == normalise_email(email))).one_or_none()


def list_users(*, session: Session, organisation_id: int) -> list[UserRow]:
    stmt = select(UserRow).where(UserRow.organisation_id == organisation_id).order_by(UserRow.id)
    return list(session.scalars(stmt))


def count_users(*, session: Session) -> int:
    return int(session.scalar(select(func.count()).select_from(UserRow)) or 0)


def set_password_hash(*, session: Session, user_id: int, password_hash: str,
                      now: datetime) -> None:
    session.execute(update(UserRow).where(UserRow.id == user_id)
                    .values(password_hash=password_hash, password_changed_at=now)
                    .execution_options(synchronize_session=False))


def set_role(*, session: Session, user_id: int, role: str) -> None:
    session.execute(update(UserRow).where(UserRow.id == user_id).values(role=role)
                    .execution_options(synchronize_session=False))


def count_admins(*, session: Session, organisation_id: int) -> int:
    return int(session.scalar(
        select(func.count()).select_from(UserRow)
        .where(UserRow.organisation_id == organisation_id, UserRow.role == "admin")) or 0)


def delete_user(*, session: Session, user_id: int) -> None:
    """Delete a user; their sessions, keys and links go with them (``CASCADE``)."""
    from dpflex.storage.models import ApiKeyRow, SessionRow, SignInLinkRow

    for model in (SessionRow, ApiKeyRow, SignInLinkRow):
        session.execute(delete(model).where(model.user_id == user_id))
    session.execute(delete(UserRow).where(UserRow.id == user_id))


def local_organisation_id(*, session: Session) -> int:
    """The id of the ``Local`` organisation (created when missing)."""
    from dpflex.storage.clock import utcnow
    from dpflex.storage.models import LOCAL_ORGANISATION

    org, _ = get_or_create_organisation(session=session, name=LOCAL_ORGANISATION, now=utcnow())
    return org.id
