"""Whether the database answers, in the words ``GET /api/health`` reports: ``"ok"`` or
``"error: ..."`` (never an exception: reporting it is what a health check is for)."""

from __future__ import annotations

from dpflex.storage.database import Database, WriteLockUnavailableError

WRITES_BLOCKED = "error: writes blocked (the SQLite write lock is held)"


def database_state(db: Database, *, write_wait_s: float) -> str:
    """``"ok"`` when the database reads (and, on SQLite, gives its write lock within
    ``write_wait_s`` [s]); else what went wrong."""
    try:
        db.check(write_wait_s=write_wait_s)
    except WriteLockUnavailableError:
        return WRITES_BLOCKED
    except Exception as exc:  # report, do not crash
        return f"error: {type(exc).__name__}"
    return "ok"
