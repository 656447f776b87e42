"""Liveness of real `dpflex worker` processes: a step longer than the lease keeps
its lease; a run cancelled while its worker is frozen, then killed, ends cancelled.

The long step is the real solver given a long limit: SCIP asked to prove optimality
(``mip_gap = 0``) of the first step of a 40-building fleet at noon on measured 10-minute
data within ``solve_time_limit_s = 30`` s and no work limit to speak of
(``scip_work_limit = 1e10``; ``perfect`` forecasts, so that the first step already sees
the noon PV), which it does not manage, so it works until its time limit (the test
checks that the step outlasted the lease). Latency is printed, not asserted: what is
asserted is the order of events (the cancelled run ends ``cancelled`` by the reaper after
its frozen worker's lease lapsed, never put back on the queue) and a hang guard.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from datetime import UTC
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.core.controllers import ControlSpec
from dpflex.core.profile import Profile
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.accounts import local_organisation_id as local_org
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.worker.queue import RunQueue
from service_support import (
    BACKENDS,
    bearer,
    create_key,
    migrated_settings,
    poll_run,
    settings_env,
    small_fleet,
    small_profile,
)

LEASE_S = 4.0
REAPER_INTERVAL_S = 0.5
LONG_STEP_S = 30.0
#: A hang guard on "within lease + reaper interval" (the measured value is printed): it
#: failed at 10.5 s on a loaded 2-core machine; only a run that loops or hangs fails 10x.
HANG_GUARD_S = 10 * (LEASE_S + REAPER_INTERVAL_S)
LONG_STEP = ControlSpec(controller="miqp", mip_gap=0.0, solve_time_limit_s=LONG_STEP_S,
                        scip_work_limit=10**10, forecast="perfect")
PRIVACY = {"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0, "delta": None,
           "seed": 5}


def _aware(stamp):
    return stamp if stamp.tzinfo is not None else stamp.replace(tzinfo=UTC)


def _timings(settings):
    return settings.model_copy(update={
        "lease_s": LEASE_S, "heartbeat_s": 1.0, "reaper_interval_s": REAPER_INTERVAL_S,
        "cancel_poll_s": 0.25})


def _from_noon(profile: Profile) -> Profile:
    """The measured profile from noon on (PV to follow from the first step)."""
    cut = slice(int(round(12 / profile.t_step_h)), None)
    return Profile(profile.timestamp[cut], profile.pv_kw[cut], profile.temp_outdoor_c[cut],
                   profile.ghi_w_m2[cut], profile.t_step_h)


def _long_run(db, *, steps=2):
    now = utcnow()
    with db.write() as s:
        fleet_row = fleet_repo.create_fleet(session=s, organisation_id=local_org(session=s),
                                            name="forty", fleet=small_fleet(40),
                                            sha256="0" * 64, now=now)
        profile_row = profile_repo.create_profile(session=s,
                                                  organisation_id=local_org(session=s),
                                                  name="july",
                                                  profile=_from_noon(small_profile(40, 1, 10)),
                                                  sha256="1" * 64,
                                                  now=now)
        run = run_repo.create_run(session=s, fleet=fleet_row, profile=profile_row,
                                  privacy=PRIVACY, control=LONG_STEP.as_dict(), accounting={},
                                  steps=steps, now=now)
    return run.id, fleet_row.id


def _worker(settings, log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "dpflex.cli", "worker"],
                            env=settings_env(settings), stdout=log.open("ab"),
                            stderr=subprocess.STDOUT)


def _log_with(log: Path, line: str, timeout_s: float) -> str:
    """The workers' log once it holds ``line`` (or at ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    text = log.read_text()
    while line not in text and time.monotonic() < deadline:
        time.sleep(0.1)
        text = log.read_text()
    return text


def _stop(*procs):
    for proc in procs:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_step_longer_than_the_lease_succeeds_in_one_attempt(backend, tmp_path):
    with migrated_settings(backend, tmp_path) as base:
        settings = _timings(base)
        db = Database.from_settings(settings)
        queue = RunQueue.from_settings(settings)
        run_id, _ = _long_run(db)
        queue.enqueue(run_id)
        log = tmp_path / "workers.log"
        first = _worker(settings, log)
        try:
            poll_run(db, run_id, lambda r: r.status == "running", 120)
            # a second worker, whose reaper would take the run over if its lease lapsed
            second = _worker(settings, log)
            try:
                done = poll_run(db, run_id, lambda r: r.status in ("succeeded", "failed",
                                                               "cancelled"), 300)
            finally:
                _stop(second)
        finally:
            _stop(first)
        with db.read() as s:
            result = run_repo.get_result(session=s, run_id=run_id)
        assert done.status == "succeeded", (done.error, log.read_text()[-3000:])
        assert done.attempts == 1, log.read_text()[-3000:]
        step_s = result.solver["wall_s"][0]
        print(f"one step of {step_s:.1f} s with a {LEASE_S} s lease: {done.attempts} attempt")
        assert step_s > 3 * LEASE_S, "the step must outlast the lease for the test to mean it"
        queue.close()
        db.dispose()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_run_cancelled_while_its_worker_is_frozen_then_killed_ends_cancelled(backend,
                                                                              tmp_path):
    with migrated_settings(backend, tmp_path) as base:
        settings = _timings(base)
        db = Database.from_settings(settings)
        queue = RunQueue.from_settings(settings)
        run_id, fleet_id = _long_run(db, steps=3)
        queue.enqueue(run_id)
        log = tmp_path / "workers.log"
        frozen = _worker(settings, log)
        standby = None
        try:
            poll_run(db, run_id, lambda r: r.status == "running", 120)
            standby = _worker(settings, log)
            os.kill(frozen.pid, signal.SIGSTOP)
            with TestClient(create_app(settings.model_copy(
                    update={"embedded_worker": False})),
                    headers=bearer(create_key(settings))) as client:
                # what the workers log from the cancel on (before it, a reaper may have
                # re-enqueued the still-queued run before the first claim: a legitimate
                # orphan rescue, the claim then skips the duplicate message)
                logged_before = len(log.read_text()) if log.exists() else 0
                answer = client.post(f"/api/runs/{run_id}/cancel")
                cancelled_at = time.monotonic()
                assert answer.status_code == 202, answer.text
                assert answer.json()["cancel_requested"] is True
                os.kill(frozen.pid, signal.SIGKILL)
                with db.read() as s:
                    lease_end = run_repo.get_run(session=s, run_id=run_id).lease_expires_at
                done = poll_run(db, run_id, lambda r: r.status != "running", 120)
                took_s = time.monotonic() - cancelled_at
                print(f"cancelled {took_s:.2f} s after the request (lease {LEASE_S} s, "
                      f"reaper every {REAPER_INTERVAL_S} s)")
                assert done.status == "cancelled", (done.error, log.read_text()[-3000:])
                # by the reaper, once the frozen worker's lease had lapsed (it logs after
                # its transaction commits, so the line may follow the status by a moment) ...
                reaped = f"run {run_id}: cancel requested and its worker stopped"
                text = _log_with(log, reaped, HANG_GUARD_S)
                assert reaped in text, text
                assert _aware(done.finished_at) >= _aware(lease_end)
                # ... never back on the queue, never claimed again
                after_cancel = text[logged_before:] if len(text) >= logged_before else text
                assert f"run {run_id}: its worker stopped; back on the queue" not in after_cancel
                assert f"run {run_id} was queued but not on the queue" not in after_cancel
                assert done.attempts == 1
                assert took_s <= HANG_GUARD_S
                assert client.delete(f"/api/runs/{run_id}").status_code == 204
                assert client.delete(f"/api/fleets/{fleet_id}").status_code == 204
        finally:
            _stop(frozen, *([standby] if standby is not None else []))
        queue.close()
        db.dispose()
