"""The organisation's privacy budget as the releases service sets it: epsilon per day and
delta, audited with both before and after; a change of delta alone keeps the budget
(read under the organisation's lock), and an unknown organisation is not found."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from dpflex.core.errors import NotFoundError
from dpflex.services import accounts
from dpflex.services import releases as release_service
from dpflex.services.audit import Actor
from dpflex.storage import migrate
from dpflex.storage.database import Database
from dpflex.storage.models import AuditRow
from service_support import sqlite_settings


@pytest.fixture
def db(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    database = Database.from_settings(settings)
    yield database
    database.dispose()


def test_a_delta_change_keeps_the_budget_and_both_are_audited(db):
    user, _ = accounts.create_user(db, organisation="Acme", email="admin@acme.example",
                                   role="admin", password=None, actor_name="setup")
    actor = Actor(organisation_id=user.organisation_id, user_id=user.id, name=user.email)
    org = release_service.set_budget(db, user.organisation_id, epsilon_per_day=4.0,
                                     delta=1e-6, actor=actor)
    assert (org.privacy_budget_epsilon_per_day, org.privacy_delta) == (4.0, 1e-6)
    org = release_service.set_budget(db, user.organisation_id, epsilon_per_day=None,
                                     delta=1e-7, actor=actor, keep_epsilon=True)
    assert (org.privacy_budget_epsilon_per_day, org.privacy_delta) == (4.0, 1e-7)
    org = release_service.set_budget(db, user.organisation_id, epsilon_per_day=None,
                                     actor=actor)  # unset: no budget
    assert (org.privacy_budget_epsilon_per_day, org.privacy_delta) == (None, 1e-7)
    with db.read() as session:
        details = [r.detail for r in session.scalars(
            select(AuditRow).where(AuditRow.action == "budget_changed").order_by(AuditRow.id))]
    assert [(d["epsilon_per_day"], d["delta_before"], d["delta"]) for d in details] == [
        (4.0, details[0]["delta_before"], 1e-6), (4.0, 1e-6, 1e-7), (None, 1e-7, 1e-7)]
    with pytest.raises(NotFoundError):
        release_service.set_budget(db, user.organisation_id + 99, epsilon_per_day=1.0,
                                   actor=actor)
