"""The domain's errors: what the core, storage and the services raise on purpose. They
know nothing of HTTP; the API (``dpflex.api.errors``) maps them to statuses and the CLI
to exit code 2."""

from __future__ import annotations

from dpflex.core.budget_figures import epsilon_left


class DpflexError(Exception):
    """Base class of every error dpflex raises on purpose."""


class InputFileError(DpflexError):
    """An uploaded or given CSV file is invalid.

    Parameters
    ----------
    file : name of the file, as the user knows it
    detail : what is wrong, in plain words
    row : 1-based data row (the header is row 0), or None when the problem is file-wide
    column : column name, or None
    """

    def __init__(
        self, file: str, detail: str, *, row: int | None = None, column: str | None = None
    ) -> None:
        self.file = file
        self.detail = detail
        self.row = row
        self.column = column
        where = [file]
        if row is not None:
            where.append(f"row {row} (line {row + 1})")
        if column is not None:
            where.append(f"column '{column}'")
        super().__init__(", ".join(where) + ": " + detail)

    def as_dict(self) -> dict[str, object]:
        return {"file": self.file, "row": self.row, "column": self.column, "detail": self.detail}


class InvalidFleetError(InputFileError):
    """The fleet CSV is invalid."""


class InvalidProfileError(InputFileError):
    """The profile CSV is invalid."""


class InvalidForecastError(InputFileError):
    """The uploaded forecast CSV is invalid."""


class InvalidTelemetryError(InputFileError):
    """The thermostat telemetry CSV is invalid."""


class InvalidParameterError(DpflexError):
    """A run parameter (option, JSON field) is invalid.

    Parameters
    ----------
    parameter : the option or field name, e.g. ``epsilon``
    detail : what is wrong
    """

    def __init__(self, parameter: str, detail: str) -> None:
        self.parameter = parameter
        self.detail = detail
        super().__init__(f"{parameter}: {detail}")


class PrivacyParameterError(InvalidParameterError):
    """epsilon, delta or sensitivity is outside its domain."""


class NotFoundError(DpflexError):
    """No such fleet, profile, run, user, key or release.

    Parameters
    ----------
    resource : what was asked for, e.g. "fleet", "profile" or "run"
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


class RunCancelledError(DpflexError):
    """The closed loop stopped because its cancel check returned True."""


class PrivacyBudgetNotSetError(DpflexError):
    """The organisation has no privacy budget yet, so nothing may be released."""

    def __init__(self, detail: str) -> None:
        self.detail = detail
        super().__init__(detail)


class PrivacyBudgetExceededError(DpflexError):
    """A release would push a 24-hour window of its PV source's ledger above the budget.

    Parameters
    ----------
    window_start, window_end : the window [start, end) (ISO 8601, UTC)
    epsilon_spent : epsilon already spent in that window [-]
    epsilon_release : what the release would add there [-]
    epsilon_cap : the budget per 24-hour window [-]
    """

    def __init__(self, *, window_start: str, window_end: str, epsilon_spent: float,
                 epsilon_release: float, epsilon_cap: float) -> None:
        self.window_start = window_start
        self.window_end = window_end
        self.epsilon_spent = epsilon_spent
        self.epsilon_release = epsilon_release
        self.epsilon_cap = epsilon_cap
        self.epsilon_remaining = epsilon_left(epsilon_cap, epsilon_spent)
        left = ("none remains" if self.epsilon_remaining <= 0.0
                else f"{self.epsilon_remaining:.6g} remains")
        self.detail = (
            f"this release would spend epsilon {epsilon_release:.6g} in the 24-hour window "
            f"{window_start} to {window_end}, where {epsilon_spent:.6g} of the budget "
            f"{epsilon_cap:.6g} per day is already spent and {left}; nothing was released"
        )
        super().__init__(self.detail)

    def as_dict(self) -> dict[str, object]:
        return {"window_start": self.window_start, "window_end": self.window_end,
                "epsilon_spent": self.epsilon_spent, "epsilon_release": self.epsilon_release,
                "epsilon_cap": self.epsilon_cap, "epsilon_remaining": self.epsilon_remaining}
