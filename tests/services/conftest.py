"""The services suite's database: a migrated one per test, on SQLite and (when the
PostgreSQL and Redis test URLs are set) PostgreSQL (``service_fixtures``); a module that
defines its own ``settings`` or ``db`` fixture uses that instead."""

from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)
