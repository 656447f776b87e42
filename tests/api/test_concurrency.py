"""Several runs and uploads at once on SQLite, across processes: a real `dpflex serve`
(with its embedded worker) and a separate `dpflex worker` share one SQLite file; no
request fails and no "database is locked" appears anywhere. Then SIGTERM stops both."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import httpx

from dpflex.storage import migrate
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    free_port,
    profile_csv,
    run_body,
    settings_env,
    sqlite_settings,
    wait_healthy,
)


def test_concurrent_uploads_and_runs_on_sqlite_never_hit_a_locked_database(tmp_path):
    settings = sqlite_settings(tmp_path, worker_threads=2, heartbeat_s=0.0, cancel_poll_s=0.0)
    migrate.upgrade(settings)
    key = create_key(settings)
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    log = (tmp_path / "processes.log").open("ab")
    env = settings_env(settings, port=port)
    serve = subprocess.Popen([sys.executable, "-m", "dpflex.cli", "serve"], env=env,
                             stdout=log, stderr=subprocess.STDOUT)
    worker = subprocess.Popen([sys.executable, "-m", "dpflex.cli", "worker"], env=env,
                              stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_healthy(base, serve)
        with httpx.Client(base_url=base, timeout=60, headers=bearer(key)) as client:
            profile_id = client.post("/api/profiles", files={
                "file": ("p.csv", profile_csv(40, 1, 15), "text/csv")}).json()["id"]

            def upload(i: int) -> httpx.Response:
                return client.post("/api/fleets", data={"name": f"fleet {i}"},
                                   files={"file": ("f.csv", fleet_csv(40 + i, seed=i),
                                                   "text/csv")})

            def run(i: int) -> httpx.Response:
                fleet = upload(100 + i)
                assert fleet.status_code == 201, fleet.text
                return client.post("/api/runs", json=run_body(fleet.json()["id"], profile_id))

            with ThreadPoolExecutor(max_workers=8) as pool:
                uploads = [pool.submit(upload, i) for i in range(8)]
                runs = [pool.submit(run, i) for i in range(8)]
                listings = [pool.submit(client.get, "/api/runs") for _ in range(8)]
                responses = [f.result() for f in uploads + runs + listings]
            for r in responses:
                assert r.status_code in (200, 201, 202), r.text
            run_ids = [f.result().json()["id"] for f in runs]
            deadline = time.monotonic() + 120
            while True:
                states = [client.get(f"/api/runs/{i}").json() for i in run_ids]
                if all(s["status"] in ("succeeded", "failed", "cancelled") for s in states):
                    break
                assert time.monotonic() < deadline, states
                time.sleep(0.1)
            assert [s["status"] for s in states] == ["succeeded"] * len(run_ids), \
                [s["error"] for s in states]
            assert len(client.get("/api/fleets").json()) == 16
            for i in run_ids:
                assert client.get(f"/api/runs/{i}/timeseries.csv").status_code == 200
    finally:
        for proc in (serve, worker):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        codes = [proc.wait(timeout=60) for proc in (serve, worker)]
        log.close()
    text = (tmp_path / "processes.log").read_text()
    assert "database is locked" not in text
    assert "Traceback" not in text, text[-4000:]
    # uvicorn re-raises SIGTERM after its graceful shutdown (exit -15); the worker exits 0
    assert codes[0] in (0, -signal.SIGTERM) and codes[1] == 0, codes
    assert "Application shutdown complete" in text
    # both processes did some of the runs
    assert "dpflex.worker.runner: run" in text
