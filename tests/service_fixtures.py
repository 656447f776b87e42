"""Fixtures shared by the storage and worker suites: a migrated database per test, on
SQLite and (when DPFLEX_TEST_POSTGRES_URL / DPFLEX_TEST_REDIS_URL are set) PostgreSQL."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from dpflex.services import accounts
from dpflex.services.audit import Actor
from dpflex.storage.database import Database
from service_support import BACKENDS, migrated_settings


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def settings(backend, tmp_path):
    with migrated_settings(backend, tmp_path) as s:
        yield s


@pytest.fixture
def db(settings) -> Iterator[Database]:
    database = Database.from_settings(settings)
    yield database
    database.dispose()


def operator_actor(db: Database, org: str = "Acme") -> Actor:
    """An operator of a new organisation ``org``, as the audit log names them."""
    user, _ = accounts.create_user(db, organisation=org, email=f"op@{org.lower()}.example",
                                   role="operator", password=None, actor_name="setup")
    return Actor(organisation_id=user.organisation_id, user_id=user.id, name=user.email)
