"""The one datetime column type: instants in UTC, aware on both sides of the database."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import DateTime
from sqlalchemy.engine import Dialect
from sqlalchemy.types import TypeDecorator


class UtcDateTime(TypeDecorator[datetime]):
    """``DateTime(timezone=True)`` (the same DDL) that keeps every instant in UTC.

    Writing refuses a naive datetime (``ValueError``: its instant is unknown) and stores
    an aware one converted to UTC; reading always gives an aware UTC datetime, on SQLite
    (which hands its text back naive: it was written in UTC) as on PostgreSQL (whose
    ``timestamptz`` comes back in the connection's time zone).
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if not isinstance(value, datetime):
            raise TypeError(f"UtcDateTime takes a datetime, got {type(value).__name__}")
        if value.tzinfo is None or value.utcoffset() is None:
            raise ValueError(f"UtcDateTime refuses the naive datetime {value.isoformat()}: "
                             "give it a time zone (UTC)")
        return value.astimezone(UTC)

    def process_result_value(self, value: Any, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if not isinstance(value, datetime):  # pragma: no cover - the drivers give datetimes
            raise TypeError(f"a UtcDateTime column held {value!r}")
        if value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value.astimezone(UTC)
