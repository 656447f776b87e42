"""A release's public link, through the public releases service: found by its token's
hash, with the public snapshot only and its release time in UTC; a malformed, unknown or
revoked token is not found alike."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from dpflex.services import accounts, pv_sources
from dpflex.services.audit import Actor
from dpflex.services.public_releases import public_release
from dpflex.services.tokens import new_token, token_hash
from dpflex.storage import migrate
from dpflex.storage import releases as release_repo
from dpflex.storage.database import Database
from service_support import sqlite_settings


@pytest.fixture
def db(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    database = Database.from_settings(settings)
    yield database
    database.dispose()


def _release(db: Database, token: str, *, revoked: bool = False) -> None:
    user, _ = accounts.create_user(db, organisation=f"Org {token[:6]}",
                                   email=f"a{token[:6].lower()}@x.example", role="admin",
                                   password=None, actor_name="setup")
    actor = Actor(organisation_id=user.organisation_id, user_id=user.id, name=user.email)
    source = pv_sources.create_source(db, actor, name="roof", sensitivity_kw=2.0)
    made = datetime(2026, 7, 1, 5, 30, tzinfo=UTC)  # as storage writes: UTC
    with db.write() as session:
        release_repo.create_release(session=session, values={
            "organisation_id": user.organisation_id, "pv_source_id": source["id"],
            "token_hash": token_hash(token), "created_by_actor": user.email,
            "created_at": made, "revoked_at": made if revoked else None,
            "mechanism": "laplace", "steps": 2, "t_step_h": 0.25, "epsilon_per_step": 1.0,
            "rho_per_step": 0.5, "delta_per_step": None, "epsilon_per_day": 4.0,
            "step_starts": ["a", "b"], "timestamps": ["t0", "t1"], "reference_kw": [1.5, 2.5],
            "spend": {}, "privacy": {"epsilon_per_step": 1.0}})


def test_a_release_is_found_by_its_token_and_never_once_revoked(db):
    token, revoked = new_token(), new_token()
    _release(db, token)
    _release(db, revoked, revoked=True)
    got = public_release(db, token)
    assert got is not None
    assert (got.timestamps, got.reference_kw, got.t_step_h, got.mechanism, got.privacy) == (
        ["t0", "t1"], [1.5, 2.5], 0.25, "laplace", {"epsilon_per_step": 1.0})
    assert got.released_at == datetime(2026, 7, 1, 5, 30, tzinfo=UTC)  # aware, UTC
    assert got.released_at.utcoffset() == timedelta(0)
    for wrong in (revoked, new_token(), "short", token + "!"):
        assert public_release(db, wrong) is None
