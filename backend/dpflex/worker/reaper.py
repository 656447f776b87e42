"""Put runs back on the queue when their worker died, and re-send lost queue messages.

Huey delivers a message at most once: if a worker dies mid-run (``kill -9``, a crash, a
lost host), its run would stay ``running`` forever. The reaper, which every worker runs
every ``reaper_interval_s`` (and once at start), finds such runs in the database:

- a ``running`` run whose lease expired (its worker process stopped heart-beating: it
  died or froze; a live worker renews its lease from a heartbeat thread even inside a
  long step), or whose lease owner is a process on this host that no longer exists,
  ends ``cancelled`` if its cancel was requested, else goes back to ``queued`` and its
  id is enqueued again, or it fails (``WorkerLostError``) once it has used
  ``max_attempts`` attempts; a queued run whose cancel was requested ends ``cancelled``;
- a ``running`` fleet fit (``dpflex.services.fleet_fits``) whose lease expired or whose
  owner is gone likewise goes back to ``queued`` and is enqueued again, or fails
  (``WorkerLostError``, naming the attempts and the last owner) after ``max_attempts``;
  a queued fit older than ``orphan_after_s`` while the queue is empty is enqueued again;
- when the queue is empty but ``queued`` runs last enqueued more than
  ``orphan_after_s`` ago exist (their message was lost: the queue file was deleted, or
  Redis was down when the API enqueued), their ids are enqueued again.

A message delivered twice is harmless: claiming is a conditional update. A wrong "dead"
verdict (e.g. containers that share a host name but not a PID namespace) only costs work:
the live worker's next heartbeat finds its lease gone and it stops without writing.
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import dataclass, field
from datetime import timedelta

from dpflex.config import Settings
from dpflex.storage import fleet_fits as fit_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database

from .queue import RunQueue

log = logging.getLogger(__name__)


def local_owner_is_dead(owner: str) -> bool:
    """True when ``owner`` (``host:pid:token``) names a process of this host that is gone.

    Workers on other hosts (or in other containers) are judged by their lease alone.
    """
    parts = owner.split(":")
    if len(parts) < 2 or parts[0] != os.uname().nodename:
        return False
    try:
        pid = int(parts[1])
    except ValueError:
        return False
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # it exists, owned by someone else
        return False
    return False


@dataclass(frozen=True)
class ReaperReport:
    requeued: list[int]
    failed: list[int]
    reenqueued: list[int]
    cancelled: list[int]
    fits_requeued: list[int] = field(default_factory=list)
    fits_failed: list[int] = field(default_factory=list)


def reap_once(*, db: Database, queue: RunQueue, settings: Settings) -> ReaperReport:
    """One pass of the reaper (see the module docstring)."""
    now = utcnow()
    queue_was_empty = queue.pending_count() == 0
    with db.write() as session:
        report = run_repo.reap_stale_runs(session=session, now=now,
                                          max_attempts=settings.max_attempts,
                                          owner_is_dead=local_owner_is_dead)
    for run_id in report.requeued:
        log.warning("run %s: its worker stopped; back on the queue", run_id)
        queue.enqueue(run_id)
    for run_id in report.failed:
        log.error("run %s: its worker stopped %s times; failed", run_id, settings.max_attempts)
    for run_id in report.cancelled:
        log.warning("run %s: cancel requested and its worker stopped; cancelled", run_id)
    with db.write() as session:
        fits = fit_repo.reap_stale_fits(session=session, now=now,
                                        max_attempts=settings.max_attempts,
                                        owner_is_dead=local_owner_is_dead)
    for fit_id in fits.requeued:
        log.warning("fleet fit %s: its worker stopped; back on the queue", fit_id)
        queue.enqueue_fit(fit_id)
    for fit_id in fits.failed:
        log.error("fleet fit %s: its worker stopped %s times; failed", fit_id,
                  settings.max_attempts)
    reenqueued: list[int] = []
    if queue_was_empty:
        cutoff = now - timedelta(seconds=settings.orphan_after_s)
        with db.write() as session:
            orphans = run_repo.queued_run_ids(session=session, enqueued_before=cutoff)
            orphans = [r for r in orphans if r not in report.requeued]
            run_repo.mark_enqueued(session=session, run_ids=orphans, now=now)
        for run_id in orphans:
            log.warning("run %s was queued but not on the queue; enqueued again", run_id)
            queue.enqueue(run_id)
        reenqueued = orphans
        with db.read() as session:
            fit_orphans = fit_repo.queued_fit_ids(session=session, created_before=cutoff)
        for fit_id in fit_orphans:
            if fit_id not in fits.requeued:
                log.warning("fleet fit %s was queued but not on the queue; enqueued again",
                            fit_id)
                queue.enqueue_fit(fit_id)
    return ReaperReport(report.requeued, report.failed, reenqueued, report.cancelled,
                        fits.requeued, fits.failed)


class Reaper(threading.Thread):
    """Calls :func:`reap_once` every ``reaper_interval_s`` until ``stop_event`` is set."""

    def __init__(self, *, db: Database, queue: RunQueue, settings: Settings,
                 stop_event: threading.Event) -> None:
        super().__init__(name="dpflex-reaper", daemon=True)
        self.db = db
        self.queue = queue
        self.settings = settings
        self.stop_event = stop_event

    def run(self) -> None:
        while not self.stop_event.is_set():
            try:
                reap_once(db=self.db, queue=self.queue, settings=self.settings)
                if self.settings.worker_alive_file is not None:
                    self.settings.worker_alive_file.touch()
            except Exception:  # keep reaping through a transient database/queue outage
                log.exception("reaper pass failed; retrying in %s s",
                              self.settings.reaper_interval_s)
            self.stop_event.wait(self.settings.reaper_interval_s)
