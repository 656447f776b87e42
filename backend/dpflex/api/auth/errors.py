"""The errors of a request's credentials (mapped to 401, 403 and 429 by
:mod:`dpflex.api.errors`): those of the accounts service, and the CSRF check's own."""

from __future__ import annotations

from dpflex.services.errors import AuthenticationError as AuthenticationError
from dpflex.services.errors import PermissionDeniedError as PermissionDeniedError
from dpflex.services.errors import TooManyAttemptsError as TooManyAttemptsError


class CsrfError(PermissionDeniedError):
    """A write with a session cookie without the CSRF token header, or from another
    origin (403)."""
