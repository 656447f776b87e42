"""Engine and sessions.

SQLite (the default) is tuned for one writer and many readers across threads and
processes: WAL journal, ``busy_timeout``, foreign keys on, and every write transaction
opened with ``BEGIN IMMEDIATE`` (it takes the write lock up front and waits for it up to
the busy timeout, instead of failing with "database is locked" when a deferred
transaction tries to upgrade its read lock). Read transactions use a plain ``BEGIN``.
PostgreSQL needs none of this; ``database_schema`` sets its ``search_path``.

Use :meth:`Database.write` for anything that changes data and :meth:`Database.read` for
the rest; both are context managers that commit (write) or roll back (read) at the end.

Every wait is bounded: opening a PostgreSQL connection (``connect_timeout``), each
PostgreSQL statement (``statement_timeout``), each SQLite statement (a progress handler
interrupts it after the same time; lock waits are bounded by the busy timeout) and the
wait for a pooled connection (``pool_timeout``). A caller that gives up waiting (an HTTP
request answered 503) marks its work with :func:`watch_caller`; a write transaction
whose caller is gone rolls back instead of committing.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import URL, Connection, make_url
from sqlalchemy.orm import Session, sessionmaker

from dpflex.config import Settings

_WRITE_OPTION = "dpflex_write"
_CALLER_GONE: ContextVar[threading.Event | None] = ContextVar("dpflex_caller_gone",
                                                              default=None)


class CallerGoneError(RuntimeError):
    """The caller stopped waiting for this write (its request was answered 503): it was
    rolled back, not committed."""


def watch_caller(gone: threading.Event) -> None:
    """Tie the writes of the current context to ``gone``: once it is set, they roll back."""
    _CALLER_GONE.set(gone)


def normalise_url(url: str) -> URL:
    """``postgresql://`` and ``postgres://`` use the psycopg 3 driver."""
    parsed = make_url(url.replace("postgres://", "postgresql://", 1))
    if parsed.drivername == "postgresql":
        parsed = parsed.set(drivername="postgresql+psycopg")
    return parsed


def sqlite_path(url: URL) -> Path | None:
    """The file of a SQLite URL (None for an in-memory database)."""
    if not url.drivername.startswith("sqlite") or url.database in (None, "", ":memory:"):
        return None
    return Path(str(url.database))


def create_db_engine(settings: Settings) -> Engine:
    """An engine for ``settings.database_url`` with the SQLite pragmas and hooks above.

    The folder of a SQLite file is created when missing.
    """
    url = normalise_url(settings.database_url)
    if url.drivername.startswith("sqlite"):
        path = sqlite_path(url)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url,
            connect_args={"timeout": settings.sqlite_busy_timeout_s, "check_same_thread": False},
            pool_size=10,
            max_overflow=20,
            pool_timeout=settings.database_pool_timeout_s,
        )
        _install_sqlite_hooks(engine, busy_timeout_ms=int(settings.sqlite_busy_timeout_s * 1000),
                              statement_timeout_s=settings.database_statement_timeout_s)
        return engine
    options = [f"-cstatement_timeout={int(settings.database_statement_timeout_s * 1000)}"]
    if settings.database_schema:
        options.append(f"-csearch_path={settings.database_schema}")
    connect_args: dict[str, Any] = {
        "options": " ".join(options),
        # libpq counts whole seconds and treats 1 as 2
        "connect_timeout": max(2, math.ceil(settings.database_connect_timeout_s)),
    }
    return create_engine(url, connect_args=connect_args, pool_pre_ping=True, pool_size=10,
                         max_overflow=20, pool_timeout=settings.database_pool_timeout_s)


_SQLITE_PROGRESS_OPS = 10_000
"""SQLite virtual-machine instructions between two looks at a statement's deadline."""


def _install_sqlite_hooks(engine: Engine, *, busy_timeout_ms: int,
                          statement_timeout_s: float) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, record: Any) -> None:
        # Let SQLAlchemy's "begin" hook issue BEGIN itself (pysqlite's implicit
        # transactions would defeat BEGIN IMMEDIATE).
        dbapi_connection.isolation_level = None
        deadline = record.info.setdefault("dpflex_deadline", [math.inf])

        def past_deadline() -> int:  # non-zero interrupts the statement
            return int(time.monotonic() > deadline[0])

        dbapi_connection.set_progress_handler(past_deadline, _SQLITE_PROGRESS_OPS)
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout = {busy_timeout_ms}")
        cursor.execute("PRAGMA journal_mode = WAL")
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "before_cursor_execute")
    def _arm(conn: Connection, *_args: Any) -> None:
        conn.connection.info.setdefault("dpflex_deadline", [math.inf])[0] = (
            time.monotonic() + statement_timeout_s)

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        if conn.get_execution_options().get(_WRITE_OPTION):
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        else:
            conn.exec_driver_sql("BEGIN")


class Database:
    """The engine and its two session factories (reads, writes)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._read = sessionmaker(bind=engine, expire_on_commit=False)
        self._write = sessionmaker(
            bind=engine.execution_options(**{_WRITE_OPTION: True}), expire_on_commit=False
        )

    @classmethod
    def from_settings(cls, settings: Settings) -> Database:
        return cls(create_db_engine(settings))

    @property
    def is_sqlite(self) -> bool:
        return self.engine.dialect.name == "sqlite"

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A session in a write transaction, committed at the end (rolled back on error,
        or when the caller is gone, see :func:`watch_caller`)."""
        with self._write() as session, session.begin():
            yield session
            gone = _CALLER_GONE.get()
            if gone is not None and gone.is_set():
                raise CallerGoneError("the request was answered before this write ended; "
                                      "rolled back")

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A session for reads; closed (its transaction rolled back) at the end. Loaded
        objects stay readable afterwards."""
        with self._read() as session:
            yield session

    def check(self, *, write_wait_s: float) -> None:
        """Raise when the database does not answer: a read of its catalogue and, on
        SQLite, the write lock within ``write_wait_s`` [s] (taken and released at once).
        On SQLite another process holding the write lock stalls every write while reads
        go on, so a health check that only read would say "ok" to a database no upload
        or run can be stored in."""
        with self.engine.connect() as conn:
            if not self.is_sqlite:
                conn.execute(text("SELECT 1"))
                return
            conn.execute(text("SELECT count(*) FROM sqlite_master"))
            conn.rollback()
            raw = conn.connection.driver_connection
            if raw is None:  # pragma: no cover - a checked-out connection has one
                return
            busy_ms = int(raw.execute("PRAGMA busy_timeout").fetchone()[0])
            raw.execute(f"PRAGMA busy_timeout = {max(1, int(write_wait_s * 1000))}")
            try:
                raw.execute("BEGIN IMMEDIATE")
                raw.execute("ROLLBACK")
            except Exception as exc:
                raise WriteLockUnavailableError(
                    f"the SQLite write lock was not free within {write_wait_s:g} s (another "
                    "process or a long write holds it)") from exc
            finally:
                raw.execute(f"PRAGMA busy_timeout = {busy_ms}")

    def dispose(self) -> None:
        self.engine.dispose()


class WriteLockUnavailableError(RuntimeError):
    """The SQLite write lock could not be taken in time."""
