"""The live ticker (worker/live_ticker.py): started and stopped with every worker
process (``dpflex worker`` and the embedded worker of ``dpflex serve`` both run a
WorkerService), it decides the due steps of running sessions tick after tick, and a
worker killed while deciding a step leaves a lease another worker takes over once it
expires: the step is decided once, with one command batch. The wall clock the ticker
reads is a simulated one the test moves (waits are hang guards, not thresholds)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from datetime import timedelta

from dpflex.services import live_steps as steps
from dpflex.storage import live_sessions as repo
from dpflex.storage.models import LiveStepRow
from dpflex.worker.live_ticker import LiveTicker
from dpflex.worker.service import WorkerService
from live_backend_support import WALL0, count, create, feed, make_org, t, wall_at
from service_support import settings_env

HANG_GUARD_S = 60.0


class MovingClock:
    """A wall clock the test sets."""

    def __init__(self) -> None:
        self.now = WALL0
        self.lock = threading.Lock()

    def __call__(self):
        with self.lock:
            return self.now

    def set(self, when) -> None:
        with self.lock:
            self.now = when


def _wait_for(predicate, what: str) -> None:
    deadline = time.monotonic() + HANG_GUARD_S
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {HANG_GUARD_S} s: {what}")
        time.sleep(0.01)


def _steps(db, sid):
    with db.read() as session:
        return {r.k: r.status for r in repo.steps_of(session=session, session_id=sid)}


def test_the_ticker_decides_due_steps_and_stops_cleanly(db):
    org = make_org(db)
    sid = create(db, org).id
    clock = MovingClock()
    stop = threading.Event()
    ticker = LiveTicker(db=db, worker_id="ticker-1", stop_event=stop, tick_s=0.05,
                        wall_clock=clock)
    ticker.start()
    try:
        for k in range(3):
            feed(db, org, sid, k)
            clock.set(wall_at(t(k) + timedelta(seconds=31)))
            _wait_for(lambda k=k: _steps(db, sid).get(k) == "decided", f"step {k} decided")
        ticks = ticker.ticks
        _wait_for(lambda: ticker.ticks > ticks + 2, "more ticks")
        assert set(_steps(db, sid)) == {0, 1, 2}  # nothing decided before its cut-off
    finally:
        stop.set()
        ticker.join(HANG_GUARD_S)
    assert not ticker.is_alive()


def test_every_worker_service_runs_a_live_ticker_and_stops_it(db, settings, queue):
    service = WorkerService(db=db, queue=queue, settings=settings, signal_handlers=False)
    assert service.live_ticker.worker_id == service.worker.owner
    # a live step's lease is the worker's setting (docs/live.md, Workers and storage)
    assert service.live_ticker.lease_s == settings.lease_s != 30.0
    service.start()
    try:
        _wait_for(lambda: service.live_ticker.ticks > 0, "a first tick")
    finally:
        service.stop()
    assert not service.live_ticker.is_alive()


_CLAIM_AND_DIE = """
import os, signal
from datetime import datetime, timedelta
from dpflex.config import Settings
from dpflex.services import live_steps as steps
from dpflex.storage.database import Database
sid, now, cutoff = int(os.environ["SID"]), datetime.fromisoformat(os.environ["NOW"]), \\
    datetime.fromisoformat(os.environ["CUTOFF"])
db = Database.from_settings(Settings())
assert steps.claim_step(db, sid, 0, "doomed", now=now, lease_s=5.0, cutoff_at=cutoff)
prep = steps.prepare_step(db, sid, 0, "doomed", wall_clock=lambda: now)
assert prep is not None and prep.commands
os.kill(os.getpid(), signal.SIGKILL)  # dies between its decision and its commit
"""


def test_a_step_claimed_by_a_killed_worker_is_taken_over_and_decided_once(db, settings):
    org = make_org(db)
    sid = create(db, org).id
    n = len(org.building_ids)
    feed(db, org, sid, 0)
    now = wall_at(t(0) + timedelta(seconds=31))
    env = settings_env(settings) | {
        "SID": str(sid), "NOW": now.isoformat(),
        "CUTOFF": (t(0) + timedelta(seconds=30)).isoformat(),
        "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", _CLAIM_AND_DIE], env=env, timeout=300,
                          capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr
    with db.read() as session:
        row = repo.get_step(session=session, session_id=sid, k=0)
    assert row is not None and row.status == "deciding" and row.lease_owner == "doomed"
    heir = steps.LiveStepWorker(db, "heir", lease_s=5.0)
    assert heir.decide_due(now + timedelta(seconds=4)) == []  # the dead one's lease runs
    assert heir.decide_due(now + timedelta(seconds=6)) == [(sid, 0)]
    assert heir.decide_due(now + timedelta(seconds=7)) == []
    with db.read() as session:
        row = repo.get_step(session=session, session_id=sid, k=0)
        assert repo.count_commands(session=session, session_id=sid) == n
    assert row is not None and row.status == "decided" and row.attempts == 2
    assert row.worker_id == "heir" and count(db, LiveStepRow, session_id=sid) == 1
