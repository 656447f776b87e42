"""The life of a run: its statuses and every move between them, defined once.

A run is created ``queued``. A worker claims it (``running``, leased, one more attempt);
it ends ``succeeded``, ``failed`` or ``cancelled``, or goes back to the queue when its
worker stops or loses the lease. A queued run can be cancelled before any worker takes
it. The three ends are final. Storage (``dpflex.storage.runs``) guards each status
update with :func:`check_move`, so a move not listed here cannot be written.
"""

from __future__ import annotations

import enum


class RunStatus(enum.StrEnum):
    """Where a run is in its life. ``queued`` and ``running`` are active."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


ACTIVE_STATUSES = (RunStatus.QUEUED.value, RunStatus.RUNNING.value)
FINAL_STATUSES = (RunStatus.SUCCEEDED.value, RunStatus.FAILED.value,
                  RunStatus.CANCELLED.value)

#: Every move a run can make, and when it makes it.
MOVES: dict[tuple[str, str], str] = {
    (RunStatus.QUEUED, RunStatus.RUNNING): "a worker claims it (leased, one more attempt)",
    (RunStatus.QUEUED, RunStatus.CANCELLED): "cancelled before a worker took it",
    (RunStatus.RUNNING, RunStatus.SUCCEEDED): "its worker stored the result",
    (RunStatus.RUNNING, RunStatus.FAILED): "the run failed, or its workers stopped "
                                           "max_attempts times",
    (RunStatus.RUNNING, RunStatus.CANCELLED): "its worker saw the cancel request, or the "
                                              "reaper found it cancelled without a worker",
    (RunStatus.RUNNING, RunStatus.QUEUED): "back to the queue: its worker stopped or lost "
                                           "the lease (the reaper)",
}


class IllegalMoveError(ValueError):
    """A status update that :data:`MOVES` does not allow (a programming error)."""


def check_move(source: str, target: str) -> str:
    """``source`` when a run may move from ``source`` to ``target``; else
    :class:`IllegalMoveError`."""
    if (source, target) not in MOVES:
        raise IllegalMoveError(f"a run cannot move from {source!r} to {target!r}")
    return source
