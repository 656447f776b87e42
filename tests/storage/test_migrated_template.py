"""The SQLite databases of the service tests are copies of one migrated template: each
copy is at the head revision, holds the migrated schema, and is its own file
(what one test writes, the next test's copy does not see)."""

from __future__ import annotations

from sqlalchemy import inspect, select

from dpflex.storage import migrate
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import OrganisationRow
from service_support import migrated_settings


def test_each_copy_of_the_template_is_at_head_and_apart(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    first.mkdir()
    second.mkdir()
    with migrated_settings("sqlite", first) as settings:
        db = Database.from_settings(settings)
        try:
            migrate.check_current(db.engine, settings)  # raises unless at head
            assert {"runs", "fleets", "audit_log"} <= set(inspect(db.engine).get_table_names())
            with db.write() as session:
                session.add(OrganisationRow(name="only in the first copy", created_at=utcnow()))
        finally:
            db.dispose()
    with migrated_settings("sqlite", second) as settings:
        db = Database.from_settings(settings)
        try:
            migrate.check_current(db.engine, settings)
            with db.read() as session:
                names = list(session.scalars(select(OrganisationRow.name)))
            assert "only in the first copy" not in names
        finally:
            db.dispose()
