"""The errors of storage itself: a database that does not answer when a process starts,
or one that is not at the latest migration.
What storage refuses (no such row, a conflicting state) raises the domain's
:class:`~dpflex.core.errors.NotFoundError` and :class:`~dpflex.core.errors.ConflictError`."""

from __future__ import annotations


class DatabaseUnreachableError(RuntimeError):
    """The database did not answer (or refused) when a process started; raised by
    :func:`dpflex.storage.schema_version.check_current_within`."""


class SchemaOutdatedError(RuntimeError):
    """The database is not at the latest migration (run ``dpflex migrate``); raised by
    :func:`dpflex.storage.schema_version.check_current`."""
