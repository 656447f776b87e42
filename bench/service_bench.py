"""Service benchmark: upload time, run throughput, crash recovery, cancel latency.

Starts real processes on loopback (``dpflex serve --no-worker`` and ``dpflex worker``)
on a fresh SQLite database (default) or on PostgreSQL + Redis (``--backend postgres``,
URLs from DPFLEX_TEST_POSTGRES_URL / DPFLEX_TEST_REDIS_URL, a fresh schema), with the
production default timings (lease 30 s, heartbeat 1 s, cancel poll 0.25 s, reaper 2 s),
and prints one JSON document::

    .venv/bin/python bench/service_bench.py [--backend sqlite|postgres] [--quick]

Every request loop is bounded in count and time; everything it starts is stopped and
its temporary folder removed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

from bench.accounts import create_admin
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.scenarios.measured import measured_profile

TERMINAL = ("succeeded", "failed", "cancelled")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Service:
    """The API process and worker processes of one benchmark, on one database."""

    def __init__(self, folder: Path, env: dict[str, str]) -> None:
        self.folder = folder
        self.env = env
        self.port = _free_port()
        self.env["DPFLEX_PORT"] = str(self.port)
        self.base = f"http://127.0.0.1:{self.port}"
        self.log = (folder / "service.log").open("ab")
        self.api: subprocess.Popen[bytes] | None = None
        self.workers: list[subprocess.Popen[bytes]] = []
        self.key = ""  # an admin's API key, made by start_api

    def _spawn(self, *args: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen([sys.executable, "-m", "dpflex.cli", *args], env=self.env,
                                stdout=self.log, stderr=subprocess.STDOUT)

    def start_api(self) -> None:
        subprocess.run([sys.executable, "-m", "dpflex.cli", "migrate"], env=self.env,
                       check=True, stdout=self.log, stderr=subprocess.STDOUT)
        _, self.key = create_admin([sys.executable, "-m", "dpflex.cli"], self.env)
        self.api = self._spawn("serve", "--no-worker")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.base}/api/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.05)
        raise RuntimeError("dpflex serve did not start; see " + str(self.folder))

    def start_worker(self) -> subprocess.Popen[bytes]:
        proc = self._spawn("worker")
        self.workers.append(proc)
        return proc

    def stop_worker(self, proc: subprocess.Popen[bytes]) -> None:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.workers.remove(proc)

    def stop(self) -> None:
        for proc in list(self.workers):
            self.stop_worker(proc)
        if self.api is not None and self.api.poll() is None:
            self.api.send_signal(signal.SIGTERM)
            try:
                self.api.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.api.kill()
                self.api.wait()
        self.log.close()


def _wait(client: httpx.Client, run_id: int, done: Callable[[dict[str, Any]], bool],
          timeout_s: float = 600.0, interval_s: float = 0.01) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        body: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()
        if done(body):
            return body
        if time.monotonic() > deadline:
            raise RuntimeError(f"run {run_id} stuck: {body['status']} {body['progress']}")
        time.sleep(interval_s)


def _run_request(fleet_id: int, profile_id: int, **extra: Any) -> dict[str, Any]:
    return {"fleet_id": fleet_id, "profile_id": profile_id,
            "privacy": {"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0,
                        "seed": 1},
            "control": {"controller": "greedy"}, **extra}


def _upload(client: httpx.Client, kind: str, name: str, text: str) -> dict[str, Any]:
    r = client.post(f"/api/{kind}", data={"name": name},
                    files={"file": (f"{name}.csv", text, "text/csv")})
    r.raise_for_status()
    body: dict[str, Any] = r.json()
    return body


def bench_upload(client: httpx.Client, repeats: int) -> dict[str, Any]:
    text = fleet_to_csv(generate_fleet(10_000, seed=1))
    times = []
    fleet_id = 0
    for i in range(repeats):
        t0 = time.perf_counter()
        fleet_id = _upload(client, "fleets", f"fleet10k-{i}", text)["id"]
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    exported = client.get(f"/api/fleets/{fleet_id}/buildings.csv")
    export_s = time.perf_counter() - t0
    assert exported.text == text
    return {"buildings": 10_000, "csv_bytes": len(text.encode()), "repeats": repeats,
            "upload_s_median": statistics.median(times), "upload_s_max": max(times),
            "export_buildings_csv_s": export_s, "fleet_id": fleet_id}


def bench_throughput(service: Service, client: httpx.Client, runs: int,
                     workers: int) -> dict[str, Any]:
    fleet_id = _upload(client, "fleets", "small", fleet_to_csv(generate_fleet(6, seed=3)))["id"]
    profile = measured_profile(days=1, t_step_min=60, n_buildings=6, start="07-11").profile
    profile_id = _upload(client, "profiles", "day", profile_to_csv(profile))["id"]
    procs = [service.start_worker() for _ in range(workers)]
    try:
        _wait(client, client.post("/api/runs", json=_run_request(fleet_id, profile_id))
              .json()["id"], lambda b: b["status"] in TERMINAL, 120)  # warm-up
        t0 = time.perf_counter()
        ids = [client.post("/api/runs", json=_run_request(fleet_id, profile_id)).json()["id"]
               for _ in range(runs)]
        for run_id in ids:
            body = _wait(client, run_id, lambda b: b["status"] in TERMINAL, 600, 0.005)
            assert body["status"] == "succeeded", body
        elapsed = time.perf_counter() - t0
    finally:
        for proc in procs:
            service.stop_worker(proc)
    return {"runs": runs, "workers": workers, "run": "6 buildings x 24 hourly steps, greedy",
            "elapsed_s": elapsed, "runs_per_min": runs / elapsed * 60}


def _demo_request(client: httpx.Client) -> dict[str, Any]:
    """The demo (100 buildings, 432 ten-minute steps, MIQP with the default controls)."""
    r = client.post("/api/demo", timeout=120)
    r.raise_for_status()
    body: dict[str, Any] = r.json()["run_request"]
    return body


def bench_crash_recovery(service: Service, client: httpx.Client, request: dict[str, Any], *,
                         standby: bool) -> dict[str, Any]:
    """kill -9 the worker running a run. ``standby``: a second worker is up and its
    reaper notices; else a new worker is started right after the kill."""
    procs = [service.start_worker() for _ in range(2 if standby else 1)]
    time.sleep(3.0)  # let the workers finish starting (imports) before the run
    run_id = client.post("/api/runs", json=request).json()["id"]
    mid = _wait(client, run_id, lambda b: b["status"] == "running" and b["progress"]["step"] > 0)
    owner_pid = int(mid["worker"].split(":")[1])
    victim = next(p for p in procs if p.pid == owner_pid)
    os.kill(victim.pid, signal.SIGKILL)
    t_kill = time.perf_counter()
    victim.wait()
    service.workers.remove(victim)
    procs.remove(victim)
    if not standby:
        procs.append(service.start_worker())
    resumed = _wait(client, run_id, lambda b: b["attempts"] == 2 and b["status"] == "running")
    t_resumed = time.perf_counter()
    done = _wait(client, run_id, lambda b: b["status"] in TERMINAL, interval_s=0.05)
    t_done = time.perf_counter()
    for proc in procs:
        service.stop_worker(proc)
    assert done["status"] == "succeeded", done
    return {"scenario": "standby worker's reaper" if standby else "new worker started after "
            "the kill", "killed_at_step": mid["progress"]["step"],
            "steps": mid["progress"]["steps"], "kill_to_resumed_s": t_resumed - t_kill,
            "kill_to_succeeded_s": t_done - t_kill, "attempts": resumed["attempts"]}


def bench_cancel(service: Service, client: httpx.Client, request: dict[str, Any],
                 repeats: int) -> dict[str, Any]:
    proc = service.start_worker()
    latencies = []
    try:
        for _ in range(repeats):
            run_id = client.post("/api/runs", json=request).json()["id"]
            _wait(client, run_id, lambda b: b["status"] == "running" and b["progress"]["step"] > 2)
            t0 = time.perf_counter()
            client.post(f"/api/runs/{run_id}/cancel").raise_for_status()
            body = _wait(client, run_id, lambda b: b["status"] in TERMINAL, interval_s=0.002)
            latencies.append(time.perf_counter() - t0)
            assert body["status"] == "cancelled", body
    finally:
        service.stop_worker(proc)
    return {"repeats": repeats, "cancel_to_cancelled_s_median": statistics.median(latencies),
            "cancel_to_cancelled_s_max": max(latencies)}


def bench_large_run(service: Service, client: httpx.Client, db_file: Path | None,
                    upload_fleet_id: int) -> dict[str, Any]:
    """A 10,000-building run of the demo's 432 ten-minute steps: storage and export."""
    profile = measured_profile(days=3, t_step_min=10, n_buildings=10_000,
                               start="07-10").profile
    profile_id = _upload(client, "profiles", "demo days", profile_to_csv(profile))["id"]
    size_before = db_file.stat().st_size if db_file else None
    proc = service.start_worker()
    try:
        t0 = time.perf_counter()
        run_id = client.post("/api/runs", json=_run_request(upload_fleet_id,
                                                            profile_id)).json()["id"]
        body = _wait(client, run_id, lambda b: b["status"] in TERMINAL, interval_s=0.1)
        run_s = time.perf_counter() - t0
    finally:
        service.stop_worker(proc)
    assert body["status"] == "succeeded", body
    t0 = time.perf_counter()
    rows = 0
    size_bytes = 0
    with client.stream("GET", f"/api/runs/{run_id}/buildings.csv", timeout=600) as r:
        for line in r.iter_lines():
            rows += 1
            size_bytes += len(line) + 1
    export_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    client.get(f"/api/runs/{run_id}").raise_for_status()
    status_s = time.perf_counter() - t0
    db_growth = (db_file.stat().st_size - size_before) if db_file and size_before else None
    return {"buildings": 10_000, "steps": profile.steps,
            "building_steps": 10_000 * profile.steps, "queue_to_succeeded_s": run_s,
            "buildings_csv_rows": rows - 1, "buildings_csv_mb": size_bytes / 1e6,
            "buildings_csv_stream_s": export_s, "database_growth_mb":
            None if db_growth is None else db_growth / 1e6, "get_run_after_s": status_s}


@contextmanager
def _environment(backend: str, folder: Path) -> Iterator[tuple[dict[str, str], Path | None]]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DPFLEX_")}
    env.update({"DPFLEX_HUEY_SQLITE_PATH": str(folder / "huey.sqlite3"),
                "DPFLEX_FRONTEND_DIR": str(folder / "no-frontend")})
    if backend == "sqlite":
        db_file = folder / "dpflex.sqlite3"
        env["DPFLEX_DATABASE_URL"] = f"sqlite:///{db_file}"
        yield env, db_file
        return
    from sqlalchemy import create_engine, text

    from dpflex.storage.database import normalise_url

    url = os.environ["DPFLEX_TEST_POSTGRES_URL"]
    schema = f"dpflex_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(normalise_url(url), isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    env.update({"DPFLEX_DATABASE_URL": url, "DPFLEX_DATABASE_SCHEMA": schema,
                "DPFLEX_REDIS_URL": os.environ["DPFLEX_TEST_REDIS_URL"],
                "DPFLEX_QUEUE_NAME": schema})
    try:
        yield env, None
    finally:
        import redis

        client = redis.Redis.from_url(os.environ["DPFLEX_TEST_REDIS_URL"])
        for key in client.scan_iter(f"huey.*{schema}*"):
            client.delete(key)
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=("sqlite", "postgres"), default="sqlite")
    parser.add_argument("--quick", action="store_true",
                        help="fewer repeats, no 10,000-building run")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="dpflex-service-bench-"))
    results: dict[str, Any] = {
        "benchmark": "dpflex service", "backend": args.backend,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "settings": "defaults: lease 30 s, heartbeat 1 s, cancel poll 0.25 s, reaper 2 s",
    }
    try:
        with _environment(args.backend, folder) as (env, db_file):
            service = Service(folder, env)
            try:
                service.start_api()
                with httpx.Client(base_url=service.base, timeout=120,
                                  headers={"Authorization": f"Bearer {service.key}"}) as client:
                    upload = bench_upload(client, 1 if args.quick else 3)
                    results["upload_10k_fleet"] = upload
                    results["throughput"] = [
                        bench_throughput(service, client, 20 if args.quick else 60, w)
                        for w in (1, 2)]
                    demo = _demo_request(client)
                    results["long_run"] = "the demo: 100 buildings, 432 steps, MIQP defaults"
                    results["crash_recovery"] = [
                        bench_crash_recovery(service, client, demo, standby=standby)
                        for standby in (False, True)]
                    results["cancel"] = bench_cancel(service, client, demo,
                                                     3 if args.quick else 5)
                    if not args.quick:
                        results["large_run"] = bench_large_run(service, client, db_file,
                                                               upload["fleet_id"])
            finally:
                service.stop()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
