"""A real `dpflex worker` killed with SIGKILL mid-run: a new worker finishes the run, the
results equal an uninterrupted run with the same seed, nothing is duplicated, and the
SQLite files pass PRAGMA integrity_check."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.core.controllers import ControlSpec
from dpflex.core.privacy import PrivacySpec
from dpflex.io.run_export import buildings_csv, timeseries_csv
from dpflex.services.run_execution import execute_run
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

N_BUILDINGS = 1500
SEED = 11
PRIVACY = {"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0, "delta": None,
           "seed": SEED}


def _start_worker(settings, log: Path) -> subprocess.Popen[bytes]:
    # heartbeat and cancel poll at every step: the run is slow enough to be caught mid-way
    env = settings_env(settings, heartbeat_s=0.0, cancel_poll_s=0.0)
    return subprocess.Popen([sys.executable, "-m", "dpflex.cli", "worker"], env=env,
                            stdout=log.open("ab"), stderr=subprocess.STDOUT)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_killed_worker_s_run_is_finished_by_another_with_identical_results(backend,
                                                                            tmp_path):
    profile = small_profile(N_BUILDINGS, 1, 5)  # 288 five-minute steps
    fleet = small_fleet(N_BUILDINGS, seed=5)
    with migrated_settings(backend, tmp_path) as settings:
        db = Database.from_settings(settings)
        queue = RunQueue.from_settings(settings)
        now = utcnow()
        with db.write() as s:
            fleet_row = fleet_repo.create_fleet(
                session=s, organisation_id=local_org(session=s),
                name="big", fleet=fleet, sha256="0" * 64, now=now)
            profile_row = profile_repo.create_profile(
                session=s, organisation_id=local_org(session=s),
                name="july", profile=profile, sha256="1" * 64, now=now)
            run_id = run_repo.create_run(
                session=s, fleet=fleet_row, profile=profile_row, privacy=PRIVACY,
                control=ControlSpec(controller="greedy").as_dict(), accounting={},
                steps=profile.steps, now=now).id
        queue.enqueue(run_id)
        log = tmp_path / "workers.log"
        first = _start_worker(settings, log)
        try:
            mid = poll_run(db, run_id, lambda r: r.status == "running" and r.progress_step >= 5,
                        proc=first)
            os.kill(first.pid, signal.SIGKILL)
            killed_at = time.monotonic()
            first.wait()
        finally:
            if first.poll() is None:
                first.kill()
                first.wait()
        with db.read() as s:
            at_kill = run_repo.get_run(session=s, run_id=run_id)
        assert at_kill.status == "running" and 5 <= mid.progress_step < profile.steps, \
            "the worker must be killed mid-run"
        second = _start_worker(settings, log)
        try:
            resumed = poll_run(db, run_id, lambda r: r.attempts == 2 and r.status != "queued",
                            proc=second)
            recovery_s = time.monotonic() - killed_at
            done = poll_run(db, run_id, lambda r: r.status in ("succeeded", "failed"), proc=second)
            assert done.status == "succeeded", (done.error, log.read_text()[-3000:])
            second.send_signal(signal.SIGTERM)
            assert second.wait(timeout=60) == 0
        finally:
            if second.poll() is None:
                second.kill()
                second.wait()
        print(f"killed at step {at_kill.progress_step}/{profile.steps}; run claimed again "
              f"{recovery_s:.2f} s after the kill (attempt {resumed.attempts})")
        assert done.attempts == 2 and done.progress_step == profile.steps

        reference = execute_run(fleet, profile, PrivacySpec(**{
            k: v for k, v in PRIVACY.items() if v is not None}),
            ControlSpec(controller="greedy"))
        with TestClient(create_app(settings.model_copy(update={"embedded_worker": False})),
                        headers=bearer(create_key(settings))) as client:
            assert client.get(f"/api/runs/{run_id}/timeseries.csv").text == \
                timeseries_csv(reference)
            assert client.get(f"/api/runs/{run_id}/buildings.csv").text == \
                buildings_csv(reference)
        with db.read() as s:
            assert run_repo.count_results(session=s, run_id=run_id) == 1
            assert run_repo.count_runs(session=s) == 1
        queue.close()
        db.dispose()
        if backend == "sqlite":
            for path in (tmp_path / "dpflex.sqlite3", tmp_path / "huey.sqlite3"):
                conn = sqlite3.connect(path)
                assert conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
                conn.close()
