"""Twenty releases at once on one PV source (twenty runs, twenty draws of noise over the
same instants) against a budget that fits three: exactly three are made and seventeen
refused with PrivacyBudgetExceededError, on SQLite and on PostgreSQL. The requests go to
two real ``dpflex serve`` processes on the same database, so the check and the spend
must be one transaction with the organisation locked across processes, not only across
threads."""

from __future__ import annotations

import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from release_support import composed, set_budget, upload_inputs
from service_support import BACKENDS as _BACKENDS
from service_support import (
    bearer,
    create_key,
    free_port,
    migrated_settings,
    run_body,
    settings_env,
    wait_for_status,
    wait_healthy,
)

RELEASES = 20
FITS = 3
STEPS = 4


@pytest.mark.parametrize("backend", _BACKENDS)
def test_twenty_concurrent_releases_against_a_budget_of_three_make_exactly_three(backend, tmp_path):
    with migrated_settings(backend, tmp_path) as settings:
        key = create_key(settings)
        with TestClient(create_app(settings), headers=bearer(key)) as client:
            fleet_id, profile_id = upload_inputs(client)
            body = run_body(fleet_id, profile_id, steps=STEPS)
            body["privacy"] = {"mechanism": "laplace", "epsilon": 0.5}
            run_ids = []
            for _ in range(RELEASES):
                r = client.post("/api/runs", json=body)
                assert r.status_code == 202, r.text
                run_ids.append(int(r.json()["id"]))
            for run_id in run_ids:
                assert wait_for_status(client, run_id, timeout_s=300)["status"] == "succeeded"
            set_budget(client, composed(FITS, steps=STEPS))
        servers, bases = [], []
        log = (tmp_path / "serve.log").open("ab")
        try:
            for _ in range(2):
                port = free_port()
                env = settings_env(settings, port=port, embedded_worker=False)
                servers.append(
                    subprocess.Popen(
                        [
                            sys.executable,
                            "-m",
                            "dpflex.cli",
                            "serve",
                            "--no-worker",
                            "--port",
                            str(port),
                            "--log-level",
                            "warning",
                        ],
                        env=env,
                        stdout=log,
                        stderr=subprocess.STDOUT,
                    )
                )
                bases.append(f"http://127.0.0.1:{port}")
            for base, proc in zip(bases, servers, strict=True):
                wait_healthy(base, proc)
            start = threading.Barrier(RELEASES)

            def release(i: int) -> httpx.Response:
                with httpx.Client(base_url=bases[i % 2], timeout=120, headers=bearer(key)) as c:
                    start.wait()
                    return c.post(f"/api/runs/{run_ids[i]}/releases")

            with ThreadPoolExecutor(max_workers=RELEASES) as pool:
                answers = list(pool.map(release, range(RELEASES)))
            made = [a for a in answers if a.status_code == 201]
            refused = [a for a in answers if a.status_code == 409]
            print(f"{backend}: {len(made)} made, {len(refused)} refused of {RELEASES}")
            assert len(made) == FITS, [a.text for a in answers if a.status_code != 409]
            assert len(refused) == RELEASES - FITS, [a.text for a in answers]
            assert {a.json()["error"] for a in refused} == {"PrivacyBudgetExceededError"}
            with httpx.Client(base_url=bases[0], timeout=60, headers=bearer(key)) as c:
                ledger = c.get(f"/api/profiles/{profile_id}/ledger").json()
                assert len(ledger["releases"]) == FITS
                assert ledger["epsilon_max_window"] == pytest.approx(composed(FITS, steps=STEPS))
                assert max(ledger["windows"]["spends"]) == FITS * STEPS
                assert len(c.get("/api/releases").json()) == FITS
                tokens = {a.json()["token"] for a in made}
                assert len(tokens) == FITS
                for a in made:
                    assert c.get(a.json()["url"]).status_code == 200
        finally:
            for proc in servers:
                proc.terminate()
            for proc in servers:
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            log.close()
