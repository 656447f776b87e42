"""The error of storage itself: a database that does not answer when a process starts.
What storage refuses (no such row, a conflicting state) raises the domain's
:class:`~dpflex.core.errors.NotFoundError` and :class:`~dpflex.core.errors.ConflictError`."""

from __future__ import annotations


class DatabaseUnreachableError(RuntimeError):
    """The database did not answer (or refused) when a process started; raised by
    :func:`dpflex.storage.migrate.check_current_within`."""
