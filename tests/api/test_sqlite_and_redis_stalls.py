"""A real `dpflex serve` whose SQLite write lock is held by another process, or whose Redis
accepts connections and never answers (PostgreSQL: test_database_outage.py).

What is proved is the outcome and the order of events: health says 503 and names what
is down, the JSON error body, nothing stored from a request answered 503, reads that do
not need the stalled part go on, and health is 200 again once the stall ends. The
latencies are printed (``-s``); the upper bounds asserted are hang guards, several times
the stated bound (health ``health_timeout_s`` = 1.5 s), so a loaded machine does not fail
them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from sqlalchemy.engine import make_url

from dpflex.config import Settings
from service_support import (
    HAVE_SCALE_OUT,
    REDIS_ENV,
    bearer,
    create_key,
    fleet_csv,
    free_port,
    migrated_settings,
    profile_csv,
    run_body,
    settings_env,
    upload_fleet,
    upload_profile,
    wait_healthy,
)
from tcp_proxy import tcp_proxy

HANG_GUARD_S = 10.0
"""Several times any stated bound: only a hang fails it."""
REQUEST_TIMEOUT_S = 2.0


def _serve(settings: Settings, tmp_path: Path, **extra) -> tuple[subprocess.Popen, str, str]:
    port = free_port()
    values = {"embedded_worker": False, "request_timeout_s": REQUEST_TIMEOUT_S, **extra}
    env = settings_env(settings, port=port, **values)
    log = (tmp_path / "serve.log").open("ab")
    proc = subprocess.Popen(
        [sys.executable, "-m", "dpflex.cli", "serve", "--log-level", "warning"],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    return proc, f"http://127.0.0.1:{port}", create_key(settings)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _timed(client: httpx.Client, method: str, path: str, **kw) -> tuple[httpx.Response, float]:
    t0 = time.monotonic()
    r = client.request(method, path, **kw)
    return r, time.monotonic() - t0


def _until_healthy(client: httpx.Client) -> float:
    t0 = time.monotonic()
    while client.get("/api/health").status_code != 200:
        assert time.monotonic() - t0 < HANG_GUARD_S * 3, "never recovered"
        time.sleep(0.05)
    return time.monotonic() - t0


HOLDER = textwrap.dedent("""
    import sqlite3, sys
    conn = sqlite3.connect(sys.argv[1], isolation_level=None)
    conn.execute("BEGIN IMMEDIATE")  # the write lock, held until told
    print("held", flush=True)
    sys.stdin.readline()
    conn.execute("ROLLBACK")
    conn.close()
""")


@pytest.fixture
def sqlite_serve(tmp_path) -> Iterator[tuple[subprocess.Popen, str, str, Path]]:
    with migrated_settings("sqlite", tmp_path) as settings:
        proc, base, key = _serve(settings, tmp_path)
        try:
            wait_healthy(base, proc)
            yield proc, base, key, Path(str(make_url(settings.database_url).database))
        finally:
            _stop(proc)


def test_a_held_sqlite_write_lock_gives_health_503_json_503_on_writes_and_recovers(
    sqlite_serve,
) -> None:
    proc, base, key, path = sqlite_serve
    with httpx.Client(base_url=base, timeout=60, headers=bearer(key)) as client:
        assert client.get("/api/health").status_code == 200
        holder = subprocess.Popen(
            [sys.executable, "-c", HOLDER, str(path)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
            health, health_s = _timed(client, "GET", "/api/health")
            reads, reads_s = _timed(client, "GET", "/api/fleets")
            static, static_s = _timed(client, "GET", "/vendor/plotly.min.js")
            write, write_s = _timed(
                client,
                "POST",
                "/api/fleets",
                data={"name": "stalled"},
                files={"file": ("f.csv", fleet_csv(3), "text/csv")},
            )
            print(
                f"SQLite write lock held: health {health.status_code} in {health_s:.2f} s, "
                f"GET /api/fleets {reads.status_code} in {reads_s:.2f} s, plotly.min.js "
                f"{static.status_code} in {static_s:.2f} s, POST /api/fleets "
                f"{write.status_code} in {write_s:.2f} s"
            )
            # "writes blocked" from the probe, or "no answer within 1.5 s" when a loaded
            # machine keeps the probe from reporting in time: down either way
            assert health.status_code == 503, health.text
            assert health.json()["database"].startswith("error"), health.text
            assert health_s < HANG_GUARD_S
            # a signed-in read records the key's use (a write): it waits on the lock too
            assert reads.status_code == 503, reads.text
            assert reads.json()["error"] == "DatabaseUnavailableError"
            assert reads_s < REQUEST_TIMEOUT_S + HANG_GUARD_S
            assert static.status_code == 200 and static_s < HANG_GUARD_S
            assert write.status_code == 503, write.text
            assert write.json()["error"] == "DatabaseUnavailableError"
            assert write_s < REQUEST_TIMEOUT_S + HANG_GUARD_S
        finally:
            if holder.stdin is not None:
                holder.stdin.write("\n")
                holder.stdin.flush()
            holder.wait(timeout=30)
        recovery_s = _until_healthy(client)
        print(f"SQLite write lock released: health 200 again after {recovery_s:.2f} s")
        after = upload_fleet(client, fleet_csv(3), name="after")
        assert after.status_code == 201, after.text
        # the write answered 503 was rolled back, not committed when the lock came free
        assert [f["name"] for f in client.get("/api/fleets").json()] == ["after"]
    assert proc.poll() is None


REDIS_STALL = pytest.mark.skipif(
    not HAVE_SCALE_OUT, reason="PostgreSQL and Redis test URLs not set"
)


@REDIS_STALL
def test_a_stalled_redis_gives_health_503_keeps_the_api_and_recovers(tmp_path) -> None:
    url = make_url(os.environ[REDIS_ENV].replace("redis://", "postgresql://", 1))
    target = (url.host or "127.0.0.1", url.port or 6379)
    with migrated_settings("postgres", tmp_path) as settings, tcp_proxy(target) as proxy:
        redis_url = os.environ[REDIS_ENV].replace(
            f"{target[0]}:{target[1]}", f"127.0.0.1:{proxy.port}", 1
        )
        # Redis waits are bounded by redis_socket_timeout_s (1 s, or queue_poll_max_s + 1)
        proc, base, key = _serve(
            settings,
            tmp_path,
            redis_url=redis_url,
            redis_socket_timeout_s=1.0,
            request_timeout_s=10.0,
        )
        try:
            wait_healthy(base, proc)
            with httpx.Client(base_url=base, timeout=60, headers=bearer(key)) as client:
                fleet = upload_fleet(client, fleet_csv(3)).json()
                profile = upload_profile(client, profile_csv(3)).json()
                proxy.freeze()
                health, health_s = _timed(client, "GET", "/api/health")
                reads, reads_s = _timed(client, "GET", "/api/runs")
                post, post_s = _timed(
                    client, "POST", "/api/runs", json=run_body(fleet["id"], profile["id"])
                )
                print(
                    f"Redis stalled: health {health.status_code} in {health_s:.2f} s, "
                    f"GET /api/runs {reads.status_code} in {reads_s:.2f} s, POST /api/runs "
                    f"{post.status_code} in {post_s:.2f} s"
                )
                assert health.status_code == 503, health.text
                assert health.json()["database"] == "ok"
                assert "error" in health.json()["queue"]
                assert health_s < HANG_GUARD_S
                assert reads.status_code == 200 and reads_s < HANG_GUARD_S
                # the run row is the record of truth: stored and answered, enqueued by a
                # worker's reaper once the queue answers again
                assert post.status_code == 202, post.text
                assert post.json()["status"] == "queued" and post_s < HANG_GUARD_S
                proxy.thaw()
                recovery_s = _until_healthy(client)
                print(f"Redis answers again: health 200 after {recovery_s:.2f} s")
                assert client.get(f"/api/runs/{post.json()['id']}").json()["status"] == "queued"
        finally:
            _stop(proc)
