"""Shared helpers of the service tests (tests/api, tests/storage, tests/worker).

Every database is made by the Alembic migrations: a temporary SQLite file per test,
copied from one template that each test process migrates on first use, or (when
DPFLEX_TEST_POSTGRES_URL and DPFLEX_TEST_REDIS_URL are set) a fresh PostgreSQL schema per
test, migrated, with its own Redis queue name, dropped afterwards.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import os
import shutil
import socket
import sqlite3
import subprocess
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pydantic import SecretStr
from sqlalchemy import create_engine, text

from dpflex.config import Settings
from dpflex.core.fleet import Fleet
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.profile import Profile
from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.scenarios.measured import measured_profile
from dpflex.storage import migrate
from dpflex.storage.database import normalise_url

POSTGRES_ENV = "DPFLEX_TEST_POSTGRES_URL"
REDIS_ENV = "DPFLEX_TEST_REDIS_URL"
HAVE_SCALE_OUT = bool(os.environ.get(POSTGRES_ENV) and os.environ.get(REDIS_ENV))

#: The backends every API test runs on: SQLite + SqliteHuey always; PostgreSQL + Redis
#: when both test URLs are set.
BACKENDS = [
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgres", id="postgres-redis", marks=pytest.mark.skipif(
        not HAVE_SCALE_OUT, reason=f"{POSTGRES_ENV} and {REDIS_ENV} not set")),
]

#: Fast timings for tests (production defaults are in dpflex.config).
FAST: dict[str, Any] = {
    "heartbeat_s": 0.05, "cancel_poll_s": 0.0, "reaper_interval_s": 0.2,
    "queue_poll_max_s": 0.05, "lease_s": 10.0, "orphan_after_s": 1.0,
    "shutdown_timeout_s": 10.0, "sqlite_busy_timeout_s": 30.0,
}


def sqlite_settings(tmp_path: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "database_url": f"sqlite:///{tmp_path / 'dpflex.sqlite3'}",
        "huey_sqlite_path": tmp_path / "huey.sqlite3",
        "redis_url": None, "frontend_dir": tmp_path / "no-frontend", **FAST, **overrides,
    }
    return Settings(**values)


@contextlib.contextmanager
def postgres_settings(tmp_path: Path, **overrides: Any) -> Iterator[Settings]:
    """Settings on a fresh schema of the test PostgreSQL and a fresh Redis queue name."""
    url = os.environ[POSTGRES_ENV]
    schema = f"dpflex_t_{uuid.uuid4().hex[:12]}"
    admin = create_engine(normalise_url(url), isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    values: dict[str, Any] = {
        "database_url": url, "database_schema": schema, "redis_url": os.environ[REDIS_ENV],
        "queue_name": schema, "huey_sqlite_path": tmp_path / "unused-huey.sqlite3",
        "frontend_dir": tmp_path / "no-frontend", **FAST, **overrides,
    }
    settings = Settings(**values)
    try:
        yield settings
    finally:
        from dpflex.worker.queue import RunQueue

        queue = RunQueue.from_settings(settings)
        queue.flush()
        queue.close()
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@functools.lru_cache(maxsize=1)
def _migrated_sqlite_template() -> Path:
    """A SQLite file migrated to head, once per test process (each xdist worker has its
    own), removed when the process ends."""
    folder = Path(tempfile.mkdtemp(prefix="dpflex-migrated-"))
    atexit.register(shutil.rmtree, folder, True)
    migrate.upgrade(sqlite_settings(folder))
    return folder / "dpflex.sqlite3"


def _copy_sqlite(source: Path, target: Path) -> None:
    """``source`` into a new file ``target`` through SQLite's backup (the pages, whatever
    the journal holds)."""
    with contextlib.closing(sqlite3.connect(source)) as src, \
            contextlib.closing(sqlite3.connect(target)) as dst:
        src.backup(dst)


@contextlib.contextmanager
def migrated_settings(backend: str, tmp_path: Path, **overrides: Any) -> Iterator[Settings]:
    """Settings of a freshly migrated database of ``backend`` ("sqlite" or "postgres"):
    for SQLite a copy of the migrated template, so a test starts from the schema at head
    without running the migrations again."""
    if backend == "sqlite":
        settings = sqlite_settings(tmp_path, **overrides)
        _copy_sqlite(_migrated_sqlite_template(), tmp_path / "dpflex.sqlite3")
        assert settings.database_url == f"sqlite:///{tmp_path / 'dpflex.sqlite3'}"
        yield settings
        return
    with postgres_settings(tmp_path, **overrides) as settings:
        migrate.upgrade(settings)
        yield settings


@functools.lru_cache(maxsize=8)
def small_profile(n_buildings: int = 6, days: int = 1, t_step_min: int = 60) -> Profile:
    """Measured July profile (pvlib/pvanalytics data), small and fast."""
    return measured_profile(days=days, t_step_min=t_step_min, n_buildings=n_buildings,
                            start="07-11").profile


def small_fleet(n: int = 6, seed: int = 3) -> Fleet:
    return generate_fleet(n, seed=seed)


def fleet_csv(n: int = 6, seed: int = 3) -> str:
    return fleet_to_csv(small_fleet(n, seed))


def profile_csv(n_buildings: int = 6, days: int = 1, t_step_min: int = 60) -> str:
    return profile_to_csv(small_profile(n_buildings, days, t_step_min))


def upload_fleet(client: Any, csv_text: str | bytes, *, name: str = "fleet",
                 file_name: str = "fleet.csv") -> Any:
    return client.post("/api/fleets", data={"name": name},
                       files={"file": (file_name, csv_text, "text/csv")})


def upload_profile(client: Any, csv_text: str | bytes, *, name: str = "profile",
                   file_name: str = "profile.csv") -> Any:
    return client.post("/api/profiles", data={"name": name},
                       files={"file": (file_name, csv_text, "text/csv")})


def run_body(fleet_id: int, profile_id: int, **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "fleet_id": fleet_id, "profile_id": profile_id,
        "privacy": {"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0, "seed": 7},
        "control": {"controller": "greedy"},
    }
    body.update(extra)
    return body


def wait_for_status(client: Any, run_id: int, statuses: tuple[str, ...] = (
        "succeeded", "failed", "cancelled"), timeout_s: float = 60.0) -> dict[str, Any]:
    """Poll GET /api/runs/{id} until its status is one of ``statuses`` (a hang guard,
    not a performance threshold)."""
    deadline = time.monotonic() + timeout_s
    while True:
        body: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()
        if body["status"] in statuses:
            return body
        if time.monotonic() > deadline:
            raise AssertionError(f"run {run_id} still {body['status']} after {timeout_s} s: "
                                 f"{body}")
        time.sleep(0.02)


def settings_env(settings: Settings, **overrides: Any) -> dict[str, str]:
    """The environment of a ``dpflex`` subprocess that uses ``settings``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DPFLEX_")}
    values = settings.model_dump() | overrides
    for key, value in values.items():
        if value is None:
            continue
        if isinstance(value, SecretStr):
            value = value.get_secret_value()
        elif isinstance(value, tuple | list):
            value = ",".join(map(str, value))
        env[f"DPFLEX_{key.upper()}"] = (("true" if value else "false") if isinstance(value, bool)
                                        else str(value))
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_healthy(url: str, proc: subprocess.Popen[Any], timeout_s: float = 300) -> float:
    """Wait until ``GET {url}/api/health`` answers 200 and return how long that took [s];
    RuntimeError if ``proc`` exits or ``timeout_s`` passes first (a hang guard: a start-up
    on a loaded 2-core machine has taken over 60 s)."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"dpflex serve exited with {proc.returncode}")
        try:
            if httpx.get(f"{url}/api/health", timeout=2).status_code == 200:
                return timeout_s - (deadline - time.monotonic())
        except httpx.HTTPError:
            pass
        time.sleep(0.05)
    raise RuntimeError("dpflex serve did not become healthy")


def poll_run(db: Any, run_id: int, predicate: Any, timeout_s: float = 120.0,
             proc: subprocess.Popen[Any] | None = None) -> Any:
    """Read run ``run_id`` until ``predicate(run)`` holds (a hang guard, not a performance
    threshold); AssertionError if ``proc`` exits or ``timeout_s`` passes first."""
    from dpflex.storage import runs as run_repo

    deadline = time.monotonic() + timeout_s
    while True:
        with db.read() as s:
            run = run_repo.get_run(session=s, run_id=run_id)
        if predicate(run):
            return run
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the worker exited with {proc.returncode}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timeout: run {run_id} is {run.status} at "
                                 f"{run.progress_step} (attempts {run.attempts})")
        time.sleep(0.01)


def create_key(settings: Settings, *, email: str = "admin@example.org", role: str = "admin",
               org: str = "Local", scope: str | None = None, password: str | None = None,
               expires_days: int | None = None) -> str:
    """An API key of a user of ``org`` (the user, and the organisation, are created when
    new) straight in the database of ``settings``; ``scope`` defaults to the role's."""
    from dpflex.api.auth.principal import ROLE_SCOPE
    from dpflex.services import accounts
    from dpflex.services.audit import Actor
    from dpflex.storage import accounts as account_repo
    from dpflex.storage.database import Database

    db = Database.from_settings(settings)
    try:
        with db.read() as session:
            user = account_repo.get_user_by_email(session=session, email=email)
        if user is None:
            user, _ = accounts.create_user(db, organisation=org, email=email, role=role,
                                           password=password, actor_name="tests")
        _, key = accounts.create_key(db, user_id=user.id, scope=scope or ROLE_SCOPE[role],
                                     expires_days=expires_days, actor=Actor(
                                         organisation_id=user.organisation_id,
                                         user_id=user.id, name="tests"))
    finally:
        db.dispose()
    return key


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


class InProcessUvicorn:
    """``create_app(settings)`` under uvicorn with ``dpflex serve``'s options, on a free
    loopback port, in a thread."""

    def __init__(self, settings: Settings) -> None:
        import uvicorn

        from dpflex.api.app import create_app
        from dpflex.api.serving import uvicorn_options

        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        config = uvicorn.Config(create_app(settings), host="127.0.0.1", port=port,
                                log_level="info", **uvicorn_options(settings))
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> InProcessUvicorn:
        self.thread.start()
        deadline = time.monotonic() + 60  # a hang guard, not a speed claim
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)
