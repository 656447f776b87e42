"""Errors of the storage layer (the API maps them to 404 and 409)."""

from __future__ import annotations

from dpflex.core.errors import DpflexError


class NotFoundError(DpflexError):
    """No such fleet, profile or run.

    Parameters
    ----------
    resource : "fleet", "profile" or "run"
    resource_id : the id asked for
    field : the request field that held the id (e.g. ``fleet_id``), if any
    """

    def __init__(self, resource: str, resource_id: object, *, field: str | None = None) -> None:
        self.resource = resource
        self.resource_id = resource_id
        self.field = field
        self.detail = f"{resource} {resource_id} does not exist"
        super().__init__(self.detail)


class ConflictError(DpflexError):
    """The request conflicts with the current state (e.g. deleting a fleet that a queued
    or running run uses, or cancelling a finished run)."""

    def __init__(self, detail: str, *, field: str | None = None) -> None:
        self.detail = detail
        self.field = field
        super().__init__(detail)


class DatabaseUnreachableError(RuntimeError):
    """The database did not answer (or refused) when a process started; raised by
    :func:`dpflex.storage.migrate.check_current_within`."""
