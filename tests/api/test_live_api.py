"""GET /api/runs/{id}/live: while a run runs, the tracking of the steps finished so far
(reference and fleet power), written by the worker with its heartbeat; the run's own
metrics stay None until it has succeeded."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.worker import runner
from dpflex.worker.queue import RunQueue
from dpflex.worker.runner import RunWorker
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
)

STEPS = 5


def _process(settings, run_id: int) -> str:
    """Run ``run_id`` in this process with a real worker; what the worker says it did."""
    db = Database.from_settings(settings)
    queue = RunQueue.from_settings(settings)
    try:
        return RunWorker(db=db, queue=queue, settings=settings).process(run_id)
    finally:
        queue.close()
        db.dispose()


def test_the_tracking_so_far_grows_with_each_finished_step(settings, monkeypatch):
    s0 = settings.model_copy(update={"embedded_worker": False, "heartbeat_s": 0.0})
    key = create_key(s0)
    with TestClient(create_app(s0), headers=bearer(key)) as client:
        fleet_id = upload_fleet(client, fleet_csv(3)).json()["id"]
        profile_id = upload_profile(client, profile_csv(3)).json()["id"]
        run_id = client.post("/api/runs", json=run_body(fleet_id, profile_id, steps=STEPS)).json()[
            "id"
        ]
        before = client.get(f"/api/runs/{run_id}/live").json()
        assert before["status"] == "queued" and before["steps_done"] == 0
        assert before["reference_kw"] == [] and before["rmse_so_far_kw"] is None
        seen: list[tuple[int, dict, dict]] = []
        real = runner.execute_run

        def watched(*args, progress, **kwargs):
            def progress_and_look(step: int, steps: int) -> None:
                progress(step, steps)  # the worker writes step and tracking, then we look
                seen.append(
                    (
                        step,
                        client.get(f"/api/runs/{run_id}/live").json(),
                        client.get(f"/api/runs/{run_id}").json(),
                    )
                )

            return real(*args, progress=progress_and_look, **kwargs)

        monkeypatch.setattr(runner, "execute_run", watched)
        assert _process(s0, run_id) == "succeeded"
        final = client.get(f"/api/runs/{run_id}/live").json()
        ts_csv = client.get(f"/api/runs/{run_id}/timeseries.csv").text.splitlines()
    header = ts_csv[0].split(",")
    rows = [dict(zip(header, line.split(","), strict=True)) for line in ts_csv[1:]]
    ref = [float(r["reference_kw"]) for r in rows]
    fleet = [float(r["fleet_power_kw"]) for r in rows]
    assert [step for step, _, _ in seen] == list(range(1, STEPS + 1))
    for step, live, run in seen[:-1]:  # the last step's view is the finished run's
        assert run["status"] == "running" and run["metrics"] is None
        assert live["status"] == "running"
        assert live["steps_done"] == step and live["steps"] == STEPS
        assert live["reference_kw"] == pytest.approx(ref[:step], abs=1e-9)
        assert live["fleet_power_kw"] == pytest.approx(fleet[:step], abs=1e-9)
        assert live["timestamp"] == [r["timestamp"] for r in rows[:step]]
        err = [f - r for f, r in zip(fleet[:step], ref[:step], strict=True)]
        assert live["rmse_so_far_kw"] == pytest.approx(
            (sum(e * e for e in err) / step) ** 0.5, abs=1e-9
        )
        names = [t["name"] for t in live["figure"]["data"]]
        assert names == ["PV P_PV", "reference P_NetPV = P_PV − noise", "fleet power"]
        assert len(live["figure"]["data"][2]["x"]) == step
        title = live["figure"]["layout"]["title"]["text"]
        assert title == f"Tracking so far: step {step} of {STEPS}"
        # the axis already spans the whole run
        assert live["figure"]["layout"]["xaxis"]["range"][1].startswith(rows[-1]["timestamp"][:10])
    assert final["status"] == "succeeded" and final["steps_done"] == STEPS
    assert final["fleet_power_kw"] == pytest.approx(fleet, abs=1e-9)
    assert final["figure"]["layout"]["title"]["text"] == f"Tracking of all {STEPS} steps"


def test_a_released_or_reclaimed_run_starts_its_tracking_over(settings):
    key = create_key(settings)
    with TestClient(
        create_app(settings.model_copy(update={"embedded_worker": False})), headers=bearer(key)
    ) as client:
        fleet_id = upload_fleet(client, fleet_csv(3)).json()["id"]
        profile_id = upload_profile(client, profile_csv(3)).json()["id"]
        run_id = client.post("/api/runs", json=run_body(fleet_id, profile_id, steps=3)).json()["id"]
        db = Database.from_settings(settings)
        live = {
            "steps_done": 1,
            "timestamp": ["2026-07-11T00:00:00+00:00"],
            "run_end": None,
            "reference_kw": [1.0],
            "fleet_power_kw": [2.0],
            "pv_kw": [1.5],
        }
        try:
            with db.write() as s:
                assert run_repo.claim_run(
                    session=s, run_id=run_id, owner="w", now=utcnow(), lease_s=60
                )
                assert run_repo.heartbeat(
                    session=s, run_id=run_id, owner="w", step=1, now=utcnow(), lease_s=60, live=live
                )
            got = client.get(f"/api/runs/{run_id}/live").json()
            assert got["steps_done"] == 1 and got["rmse_so_far_kw"] == pytest.approx(1.0)
            assert client.get(f"/api/runs/{run_id}").json()["metrics"] is None
            with db.write() as s:
                assert run_repo.release_run(session=s, run_id=run_id, owner="w", now=utcnow())
            assert client.get(f"/api/runs/{run_id}/live").json()["steps_done"] == 0
        finally:
            db.dispose()


def test_a_cancelled_run_keeps_the_tracking_of_every_step_it_counts(settings, monkeypatch):
    # no heartbeat between steps: the last one written before the cancel is stale, so the
    # kept tracking must come from the end of the run, not from the last heartbeat
    s0 = settings.model_copy(update={"embedded_worker": False, "heartbeat_s": 3000.0,
                                     "lease_s": 3600.0, "cancel_poll_s": 0.0})
    key = create_key(s0)
    cancel_after = 3
    with TestClient(create_app(s0), headers=bearer(key)) as client:
        fleet_id = upload_fleet(client, fleet_csv(3)).json()["id"]
        profile_id = upload_profile(client, profile_csv(3)).json()["id"]
        run_id = client.post("/api/runs", json=run_body(fleet_id, profile_id, steps=STEPS)).json()[
            "id"
        ]
        real = runner.execute_run

        def cancelled_midway(*args, progress, **kwargs):
            def progress_then_cancel(step: int, steps: int) -> None:
                progress(step, steps)
                if step == cancel_after:
                    assert client.post(f"/api/runs/{run_id}/cancel").status_code == 202

            return real(*args, progress=progress_then_cancel, **kwargs)

        monkeypatch.setattr(runner, "execute_run", cancelled_midway)
        assert _process(s0, run_id) == "cancelled"
        run = client.get(f"/api/runs/{run_id}").json()
        live = client.get(f"/api/runs/{run_id}/live").json()
    assert run["status"] == "cancelled" and run["progress"]["step"] == cancel_after
    assert live["status"] == "cancelled"
    assert live["steps_done"] == cancel_after
    assert len(live["reference_kw"]) == len(live["fleet_power_kw"]) == cancel_after
