"""API fixtures: a migrated database per test (SQLite, and PostgreSQL + Redis when the
test URLs are set) and a TestClient of create_app(settings) inside ``with``, signed in
with an API key of an admin of ``Local`` (``admin_key``)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.config import Settings
from service_support import BACKENDS, bearer, create_key, migrated_settings


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def settings(backend: str, tmp_path) -> Iterator[Settings]:
    with migrated_settings(backend, tmp_path) as s:
        yield s


@pytest.fixture
def admin_key(settings: Settings) -> str:
    return create_key(settings)


@pytest.fixture
def client(settings: Settings, admin_key: str) -> Iterator[TestClient]:
    with TestClient(create_app(settings), headers=bearer(admin_key)) as c:
        yield c


@pytest.fixture
def idle_client(settings: Settings, admin_key: str) -> Iterator[TestClient]:
    """An API without a worker: runs stay queued."""
    with TestClient(create_app(settings.model_copy(update={"embedded_worker": False})),
                    headers=bearer(admin_key)) as c:
        yield c
