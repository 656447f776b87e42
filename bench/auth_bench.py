"""The cost of authentication per request: ``GET /api/runs/{id}`` with an API key (and
with a session cookie) against the same request without authentication, in one run.

Two uvicorn servers in this process serve the same database: one as built (keys and
sessions checked: one indexed lookup, one SHA-256 and a constant-time compare; the
key's last-used time written at most once a minute), one with the authentication
dependency replaced by a fixed principal. Requests alternate between them over
keep-alive connections, so both see the same machine load. Prints JSON (milliseconds)
and keeps it in ``bench/results/auth.json``.

    .venv/bin/python bench/auth_bench.py [--requests 2000] [--backend sqlite|postgres]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import uvicorn

from dpflex.api.app import create_app
from dpflex.api.auth.dependencies import authenticate
from dpflex.api.auth.principal import Principal
from dpflex.config import Settings
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet_gen import generate_fleet
from dpflex.scenarios.measured import measured_profile
from dpflex.services import accounts
from dpflex.services.audit import Actor
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import migrate
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.accounts import local_organisation_id
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results" / "auth.json"


def _settings(backend: str, folder: Path) -> Settings:
    common: dict[str, Any] = {"embedded_worker": False, "frontend_dir": folder / "none"}
    if backend == "sqlite":
        return Settings(database_url=f"sqlite:///{folder / 'dpflex.sqlite3'}",
                        huey_sqlite_path=folder / "huey.sqlite3", **common)
    url = os.environ["DPFLEX_TEST_POSTGRES_URL"]
    schema = f"dpflex_authbench_{os.getpid()}"
    from sqlalchemy import create_engine, text

    from dpflex.storage.database import normalise_url

    admin = create_engine(normalise_url(url), isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    admin.dispose()
    return Settings(database_url=url, database_schema=schema,
                    redis_url=os.environ.get("DPFLEX_TEST_REDIS_URL"), queue_name=schema,
                    **common)


def _world(settings: Settings) -> tuple[int, str, str, Principal]:
    """One run of Local, an admin with an API key and a session: (run id, key, session
    cookie, the admin as a principal)."""
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    try:
        user, _ = accounts.create_user(db, organisation="Local", email="bench@localhost",
                                       role="admin", password=None,
                                       actor_name="dpflex auth bench")
        _, key = accounts.create_key(db, user_id=user.id, scope="read", actor=Actor(
            organisation_id=user.organisation_id, user_id=user.id, name="dpflex auth bench"))
        session = accounts.start_session(db, settings, user)
        now = utcnow()
        with db.write() as s:
            org = local_organisation_id(session=s)
            fleet = fleet_repo.create_fleet(session=s, organisation_id=org, name="f",
                                            fleet=generate_fleet(10, seed=1),
                                            sha256="0" * 64, now=now)
            profile = profile_repo.create_profile(
                session=s, organisation_id=org, name="p", sha256="1" * 64, now=now,
                profile=measured_profile(days=1, t_step_min=60, n_buildings=10,
                                         start="07-11").profile)
            run_id = run_repo.create_run(
                session=s, fleet=fleet, profile=profile,
                privacy={"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0,
                         "delta": None, "seed": None},
                control=ControlSpec(controller="greedy").as_dict(), accounting={}, steps=24,
                now=now).id
        principal = Principal(user_id=user.id, email=user.email, role="admin",
                              organisation_id=org, scope="admin", via="key", key_id="bench")
    finally:
        db.dispose()
    return run_id, key, session.token, principal


class _Server:
    def __init__(self, app: Any) -> None:
        config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning",
                                lifespan="on")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        while not self.server.started:
            time.sleep(0.01)
        port = self.server.servers[0].sockets[0].getsockname()[1]
        self.url = f"http://127.0.0.1:{port}"

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


def _stats(ms: list[float]) -> dict[str, float]:
    ordered = sorted(ms)
    return {"p50_ms": round(statistics.median(ordered), 3),
            "p95_ms": round(ordered[int(0.95 * (len(ordered) - 1))], 3),
            "mean_ms": round(statistics.fmean(ordered), 3), "n": len(ordered)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=2000, help="per variant")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--backend", choices=("sqlite", "postgres"), default="sqlite")
    parser.add_argument("--no-save", action="store_true")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="dpflex-auth-bench-"))
    settings = _settings(args.backend, folder)
    run_id, key, cookie, principal = _world(settings)
    guarded = create_app(settings)
    open_app = create_app(settings)
    open_app.dependency_overrides[authenticate] = lambda: principal
    servers = {"guarded": _Server(guarded), "open": _Server(open_app)}
    variants = {
        "no_auth": (servers["open"].url, {}),
        "api_key": (servers["guarded"].url, {"Authorization": f"Bearer {key}"}),
        "session_cookie": (servers["guarded"].url, {"Cookie": f"dpflex_session={cookie}"}),
    }
    clients = {name: httpx.Client(base_url=url, headers=headers, timeout=30)
               for name, (url, headers) in variants.items()}
    path = f"/api/runs/{run_id}"
    times: dict[str, list[float]] = {name: [] for name in variants}
    try:
        for i in range(args.warmup + args.requests):
            for name, client in clients.items():
                t = time.perf_counter()
                r = client.get(path)
                elapsed = 1000 * (time.perf_counter() - t)
                if r.status_code != 200:
                    raise RuntimeError(f"{name}: {r.status_code} {r.text}")
                if i >= args.warmup:
                    times[name].append(elapsed)
    finally:
        for client in clients.values():
            client.close()
        for server in servers.values():
            server.stop()
    result: dict[str, Any] = {
        "benchmark": "authentication cost per request, GET /api/runs/{id}",
        "backend": args.backend,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "method": "two uvicorn servers in one process on one database, requests "
                  "alternating no_auth / api_key / session_cookie over keep-alive httpx "
                  f"connections; {args.warmup} warm-up rounds dropped",
        **{name: _stats(ms) for name, ms in times.items()},
    }
    for name in ("api_key", "session_cookie"):
        result[f"{name}_added_ms"] = {
            "p50": round(result[name]["p50_ms"] - result["no_auth"]["p50_ms"], 3),
            "p95": round(result[name]["p95_ms"] - result["no_auth"]["p95_ms"], 3)}
    text = json.dumps(result, indent=2)
    print(text)
    if not args.no_save:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
