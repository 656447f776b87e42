"""RunWorker.process and the reaper, driven directly (no consumer threads)."""

from __future__ import annotations

import json
import threading

import numpy as np

from dpflex.core.controllers import ControlSpec
from dpflex.core.privacy import PrivacySpec
from dpflex.services.run_execution import execute_run
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.accounts import local_organisation_id as local_org
from dpflex.storage.clock import utcnow
from dpflex.storage.models import RunRow
from dpflex.worker.reaper import local_owner_is_dead, reap_once
from dpflex.worker.runner import RunWorker, _Monitor
from service_support import small_fleet, small_profile


def _queued_run(db, n=5, steps=None, seed=7, control=None):
    now = utcnow()
    profile = small_profile()
    with db.write() as s:
        fleet_row = fleet_repo.create_fleet(
            session=s, organisation_id=local_org(session=s),
            name="f", fleet=small_fleet(n), sha256="0" * 64, now=now)
        profile_row = profile_repo.create_profile(
            session=s, organisation_id=local_org(session=s),
            name="p", profile=profile, sha256="1" * 64, now=now)
        run = run_repo.create_run(
            session=s, fleet=fleet_row, profile=profile_row,
            privacy={"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0,
                     "delta": None, "seed": seed},
            control=(control or ControlSpec(controller="greedy")).as_dict(), accounting={},
            steps=steps or profile.steps, now=now)
    return run.id, fleet_row.id


def _run(db, run_id):
    with db.read() as s:
        return run_repo.get_run(session=s, run_id=run_id)


def test_it_runs_a_queued_run_and_stores_compact_results(db, queue, settings):
    run_id, _ = _queued_run(db)
    worker = RunWorker(db=db, queue=queue, settings=settings)
    assert worker.process(run_id) == "succeeded"
    run = _run(db, run_id)
    assert (run.status, run.attempts, run.progress_step, run.lease_owner) == (
        "succeeded", 1, 24, None)
    expected = execute_run(small_fleet(5), small_profile(),
                           PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7),
                           ControlSpec(controller="greedy"))
    with db.read() as s:
        result = run_repo.get_result(session=s, run_id=run_id)
        record = run_repo.get_building_record(session=s, run_id=run_id)
    assert record is not None
    np.testing.assert_array_equal(record.hvac_on, expected.result.hvac_on)
    np.testing.assert_array_equal(record.temp_indoor_c, expected.result.temp_indoor_c[:24])
    assert record.building_ids == list(expected.fleet.building_id)
    assert len(result.hvac_on) < 24 * 5  # compressed below one byte per building-step


def test_a_run_with_a_deadline_stores_which_path_decided_each_step(db, queue, settings):
    # a 0 s deadline leaves the MIQP no time: every step is decided by the fallback chain
    control = ControlSpec(horizon_steps=2, deadline_s=0.0)
    run_id, _ = _queued_run(db, control=control)
    worker = RunWorker(db=db, queue=queue, settings=settings)
    assert worker.process(run_id) == "succeeded"
    with db.read() as s:
        result = run_repo.get_result(session=s, run_id=run_id)
    assert result.solver["decided_by"] == ["greedy"] * 24
    assert all("no time for the MIQP" in r for r in result.solver["deadline_reason"])
    manifest = json.loads(result.manifest_json)
    assert manifest["control"]["deadline_s"] == 0.0
    assert manifest["metrics"]["steps_deadline_greedy"] == 24


def test_a_message_delivered_twice_runs_once(db, queue, settings):
    run_id, _ = _queued_run(db)
    worker = RunWorker(db=db, queue=queue, settings=settings)
    assert worker.process(run_id) == "succeeded"
    assert worker.process(run_id) == "skipped"
    assert worker.process(987654) == "skipped"
    with db.read() as s:
        assert run_repo.count_results(session=s, run_id=run_id) == 1
    assert _run(db, run_id).attempts == 1


def test_a_cancel_request_stops_the_run_before_the_next_step(db, queue, settings,
                                                             monkeypatch):
    run_id, _ = _queued_run(db)
    worker = RunWorker(db=db, queue=queue, settings=settings.model_copy(
        update={"heartbeat_s": 0.0, "cancel_poll_s": 0.0}))
    original = _Monitor.progress

    def progress_then_cancel(self, step, steps):  # the operator cancels after step 3
        original(self, step, steps)
        if step == 3:
            with db.write() as s:
                assert run_repo.request_cancel(session=s, run_id=run_id,
                                               now=utcnow()) == "running"

    monkeypatch.setattr(_Monitor, "progress", progress_then_cancel)
    assert worker.process(run_id) == "cancelled"
    run = _run(db, run_id)
    assert run.status == "cancelled" and run.progress_step == 3
    with db.read() as s:
        assert run_repo.count_results(session=s, run_id=run_id) == 0


def test_a_stopping_worker_gives_its_run_back_to_the_queue(db, queue, settings):
    queue.flush()
    run_id, _ = _queued_run(db)
    stop = threading.Event()
    stop.set()
    worker = RunWorker(db=db, queue=queue, settings=settings, stop_event=stop)
    assert worker.process(run_id) == "released"
    run = _run(db, run_id)
    assert (run.status, run.attempts, run.lease_owner) == ("queued", 0, None)
    assert queue.pending_count() == 1


def test_a_worker_that_lost_its_lease_writes_nothing(db, queue, settings, monkeypatch):
    run_id, _ = _queued_run(db)
    worker = RunWorker(db=db, queue=queue, settings=settings.model_copy(
        update={"heartbeat_s": 0.0}))
    original = _Monitor.progress

    def taken_over(self, step, steps):  # the reaper gave the run to another worker
        if step == 2:
            with db.write() as s:
                s.get(RunRow, run_id).lease_owner = "someone-else"
        original(self, step, steps)

    monkeypatch.setattr(_Monitor, "progress", taken_over)
    assert worker.process(run_id) == "lost"
    run = _run(db, run_id)
    assert run.status == "running" and run.lease_owner == "someone-else"
    with db.read() as s:
        assert run_repo.count_results(session=s, run_id=run_id) == 0


def test_a_run_whose_fleet_was_deleted_fails_with_a_clear_error(db, queue, settings):
    run_id, fleet_id = _queued_run(db)
    with db.write() as s:
        fleet_repo.delete_fleet(session=s, fleet_id=fleet_id)
    assert RunWorker(db=db, queue=queue, settings=settings).process(run_id) == "failed"
    run = _run(db, run_id)
    assert run.status == "failed" and run.error["error"] == "InputsGoneError"


def test_the_reaper_requeues_runs_of_dead_workers_and_lost_messages(db, queue, settings):
    queue.flush()
    dead, _ = _queued_run(db)
    orphan, _ = _queued_run(db)
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=dead, owner="nohost:1:x", now=utcnow(),
                           lease_s=-1.0)  # lease already expired
    fast = settings.model_copy(update={"orphan_after_s": 0.0})
    report = reap_once(db=db, queue=queue, settings=fast)
    assert report.requeued == [dead]
    assert report.reenqueued == [orphan]
    assert queue.pending_count() == 2
    assert _run(db, dead).status == "queued"
    worker = RunWorker(db=db, queue=queue, settings=settings)
    assert worker.process(dead) == "succeeded"
    assert _run(db, dead).attempts == 2


def test_only_gone_local_processes_count_as_dead():
    import os
    import subprocess
    import sys

    host = os.uname().nodename
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    assert local_owner_is_dead(f"{host}:{proc.pid}:abc")
    assert not local_owner_is_dead(f"{host}:{os.getpid()}:abc")
    assert not local_owner_is_dead(f"{host}:1:abc")  # init is alive
    assert not local_owner_is_dead(f"another-host:{proc.pid}:abc")
    assert not local_owner_is_dead("garbage")


def test_a_failure_after_the_closed_loop_fails_the_run_at_once_with_its_cause(
        db, queue, settings, monkeypatch):
    run_id, _ = _queued_run(db)

    def broken_manifest(output):  # the manifest cannot be written (e.g. a value JSON refuses)
        raise ValueError("Out of range float values are not JSON compliant")

    monkeypatch.setattr("dpflex.worker.runner.manifest_json", broken_manifest)
    assert RunWorker(db=db, queue=queue, settings=settings).process(run_id) == "failed"
    run = _run(db, run_id)
    assert (run.status, run.attempts, run.lease_owner) == ("failed", 1, None)
    assert run.error == {"error": "ValueError",
                         "detail": "Out of range float values are not JSON compliant"}


def test_a_run_stored_with_parameters_that_cannot_run_fails_with_the_parameter_named(
        db, queue, settings):
    run_id, _ = _queued_run(db)
    with db.write() as s:  # stored by a version that did not bound epsilon from below
        row = s.get(RunRow, run_id)
        row.privacy = {**row.privacy, "epsilon": 1e-300}
    assert RunWorker(db=db, queue=queue, settings=settings).process(run_id) == "failed"
    run = _run(db, run_id)
    assert run.attempts == 1 and run.error["error"] == "PrivacyParameterError"
    assert "epsilon" in run.error["detail"]


def test_the_heartbeat_thread_renews_the_lease_while_a_step_computes(db, queue, settings,
                                                                     monkeypatch):
    run_id, _ = _queued_run(db, steps=2)
    worker = RunWorker(db=db, queue=queue, settings=settings.model_copy(
        update={"heartbeat_s": 0.05, "lease_s": 1.0}))
    beats = []
    release = threading.Event()
    original = _Monitor._beat

    def counting_beat(self, step):
        beats.append(step)
        if len(beats) >= 5:
            release.set()
        return original(self, step)

    def slow_progress(self, step, steps):  # the first step "computes" until 5 beats passed
        assert release.wait(timeout=60), "no heartbeat while the step computed"

    monkeypatch.setattr(_Monitor, "_beat", counting_beat)
    monkeypatch.setattr(_Monitor, "progress", slow_progress)
    assert worker.process(run_id) == "succeeded"
    assert len(beats) >= 5
