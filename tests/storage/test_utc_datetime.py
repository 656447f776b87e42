"""The datetime column type: naive datetimes are refused, every instant reads back aware
in UTC (stored rows, selected columns and aggregates), on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import pytest
from sqlalchemy import DateTime, func, select, text
from sqlalchemy.exc import StatementError

from dpflex.storage.models import Base, SignInFailureRow
from dpflex.storage.utc_datetime import UtcDateTime

PLUS_TWO = timezone(timedelta(hours=2))


def test_every_datetime_column_of_the_models_is_utc_datetime():
    columns = [c for t in Base.metadata.tables.values() for c in t.columns]
    assert sum(isinstance(c.type, UtcDateTime) for c in columns) > 40
    assert [c for c in columns if isinstance(c.type, DateTime)] == []


def test_a_naive_datetime_is_refused_naming_the_type(db):
    with pytest.raises(StatementError) as err, db.write() as session:
        session.add(SignInFailureRow(bucket="b", created_at=datetime(2026, 1, 1, 12)))
        session.flush()
    assert isinstance(err.value.orig, ValueError)
    assert "UtcDateTime refuses the naive datetime 2026-01-01T12:00:00" in str(err.value)
    with db.read() as session:
        assert session.scalar(select(func.count()).select_from(SignInFailureRow)) == 0


def test_a_naive_datetime_is_refused_in_a_comparison_too(db):
    with pytest.raises(StatementError, match="naive"), db.read() as session:
        session.scalars(select(SignInFailureRow)
                        .where(SignInFailureRow.created_at < datetime(2026, 1, 1))).all()


def test_instants_read_back_aware_in_utc_whatever_offset_they_were_written_with(db):
    written = [datetime(2026, 1, 1, 12, tzinfo=UTC), datetime(2026, 1, 1, 12, tzinfo=PLUS_TWO),
               datetime(2026, 7, 1, 0, 30, tzinfo=timezone(timedelta(hours=-5)))]
    with db.write() as session:
        session.add_all([SignInFailureRow(bucket=f"b{i}", created_at=t)
                         for i, t in enumerate(written)])
    with db.read() as session:
        rows = session.scalars(select(SignInFailureRow).order_by(SignInFailureRow.bucket)).all()
        selected = session.scalars(select(SignInFailureRow.created_at)
                                   .order_by(SignInFailureRow.bucket)).all()
        oldest = session.scalar(select(func.min(SignInFailureRow.created_at)))
        after_ten = session.scalars(select(SignInFailureRow.bucket).where(
            SignInFailureRow.created_at > datetime(2026, 1, 1, 11, tzinfo=PLUS_TWO))).all()
    for got in ([r.created_at for r in rows], list(selected)):
        assert got == written  # the same instants ...
        assert all(t.tzinfo is UTC for t in got)  # ... in UTC, aware
    assert [r.created_at.hour for r in rows] == [12, 10, 5]
    assert oldest == written[1] and oldest is not None and oldest.tzinfo is UTC
    # the comparison is by instant: 11:00+02:00 is 09:00 UTC
    assert sorted(after_ten) == ["b0", "b1", "b2"]


def test_postgresql_in_another_time_zone_still_reads_utc(db, backend):
    if backend != "postgres":
        pytest.skip("the connection's time zone is PostgreSQL's")
    at = datetime(2026, 3, 1, 8, tzinfo=UTC)
    with db.write() as session:
        session.add(SignInFailureRow(bucket="tz", created_at=at))
    with db.read() as session:
        session.execute(text("SET LOCAL TIME ZONE 'Asia/Kolkata'"))
        raw = session.execute(text("SELECT created_at FROM signin_failures")).scalar_one()
        typed = session.scalars(select(SignInFailureRow.created_at)).one()
    assert raw.utcoffset() == timedelta(hours=5, minutes=30)  # what the driver hands back
    assert typed == at and typed.tzinfo is UTC
