"""Service settings, read from ``DPFLEX_*`` environment variables (pydantic-settings).

Every default works with nothing installed beyond the package: the database is a SQLite
file under ``./data/`` and so is the job queue (SqliteHuey). Setting
``DPFLEX_DATABASE_URL`` to a ``postgresql://`` URL and ``DPFLEX_REDIS_URL`` to a
``redis://`` URL scales out: several API processes and workers on several hosts.

Nothing here is read at import time: :func:`get_settings` is called by the CLI, the app
factory and the worker entry point, and tests pass their own :class:`Settings`.
"""

from __future__ import annotations

from functools import lru_cache
from ipaddress import ip_address, ip_network
from pathlib import Path
from typing import Annotated

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

_REPO_ROOT = Path(__file__).resolve().parents[2]


def _default_frontend_dir() -> Path:
    return _REPO_ROOT / "frontend"


class Settings(BaseSettings):
    """Settings of the API, the worker and the CLI service commands.

    Attributes
    ----------
    database_url : SQLAlchemy URL; ``sqlite:///./data/dpflex.sqlite3`` (default) or
        ``postgresql://user@host:5432/db`` (the ``psycopg`` 3 driver is used)
    database_schema : PostgreSQL schema to use (``search_path``); None: the default one
    redis_url : ``redis://host:6379/0`` selects RedisHuey; None: SqliteHuey
    huey_sqlite_path : file of the SqliteHuey queue (when ``redis_url`` is None)
    queue_name : Huey queue name (several deployments can share one Redis)
    upload_limit_mb : largest request body accepted [MB]; larger gets 413
    sqlite_busy_timeout_s : how long a SQLite writer waits for the write lock [s]
    database_connect_timeout_s : how long opening a PostgreSQL connection may take [s]
    database_statement_timeout_s : longest statement on PostgreSQL (``statement_timeout``);
        on SQLite a statement is interrupted after this long [s]
    database_pool_timeout_s : how long a request waits for a free pooled connection [s]
    redis_socket_timeout_s : connect and read timeout of the Redis queue's sockets [s]
    health_timeout_s : ``/api/health`` reports a database or queue that has not answered
        within this long as down [s]
    startup_timeout_s : ``dpflex serve`` and ``dpflex worker`` exit with a message when
        their database has not answered the schema check within this long [s]
    db_concurrency : requests that may use the database at once in one API process; the
        others wait up to ``database_pool_timeout_s`` (static files never wait) [-]
    request_timeout_s : a request that uses the database and has not started its response
        this long after its body arrived is answered 503 ``DatabaseUnavailableError``
        (the time the client takes to send the body does not count) [s]
    lease_s : a claimed run belongs to its worker for this long after each heartbeat [s]
    heartbeat_s : how often a worker renews its lease and writes progress [s]
    cancel_poll_s : how often a worker reads the run's cancel flag [s]
    reaper_interval_s : how often a worker looks for runs whose worker died [s]
    orphan_after_s : a queued run whose queue message was lost (queue empty) is
        re-enqueued after this long [s]
    max_attempts : a run whose worker died this many times is marked failed
    worker_threads : worker threads per worker process (and in the embedded worker)
    embedded_worker : ``dpflex serve`` runs a worker in the API process
    queue_poll_max_s : longest pause between two polls of an empty SqliteHuey queue [s]
    shutdown_timeout_s : how long a stopping worker waits for its runs to let go [s]
    host, port : where ``dpflex serve`` listens
    frontend_dir : static dashboard folder served at ``/`` when it holds index.html
    migrations_dir : Alembic folder (``migrations/``); None: found next to the package
    worker_alive_file : a worker touches this file at every reaper pass (container health
        checks read its age); None: no file
    secret_key : the deployment's secret (signing, hashing); required by ``dpflex serve``
        on any address but loopback; None: not set
    cors_origins : origins allowed to call the API from a browser (CORS), comma-separated
        in ``DPFLEX_CORS_ORIGINS``; empty (default): no CORS headers at all
    trusted_proxies : addresses (or networks, ``10.0.0.0/8``) of the reverse proxies whose
        ``X-Forwarded-For`` and ``X-Forwarded-Proto`` ``dpflex serve`` believes,
        comma-separated in ``DPFLEX_TRUSTED_PROXIES``; empty (default): none, the client
        address is the connection's peer
    session_ttl_h : a browser session ends this long after sign-in [h]
    signin_link_ttl_h : the first-run one-time sign-in link is valid this long [h]
    signin_max_failures : failed sign-ins per account, and per client address, within
        ``signin_window_s`` before further attempts get 429
    signin_window_s : the window in which failed sign-ins are counted [s]
    quota_active_runs : queued + running runs per organisation (429 above)
    quota_stored_mb : fleets, profiles and run results stored per organisation [MB]
        (413 above)
    quota_buildings_per_fleet : buildings in one fleet (413 above)
    """

    model_config = SettingsConfigDict(env_prefix="DPFLEX_", extra="ignore")

    database_url: str = "sqlite:///./data/dpflex.sqlite3"
    database_schema: str | None = None
    redis_url: str | None = None
    huey_sqlite_path: Path = Path("./data/huey.sqlite3")
    queue_name: str = "dpflex"
    upload_limit_mb: float = Field(default=20.0, gt=0)
    sqlite_busy_timeout_s: float = Field(default=30.0, gt=0)
    database_connect_timeout_s: float = Field(default=5.0, gt=0)
    database_statement_timeout_s: float = Field(default=30.0, gt=0)
    database_pool_timeout_s: float = Field(default=10.0, gt=0)
    redis_socket_timeout_s: float = Field(default=5.0, gt=0)
    health_timeout_s: float = Field(default=1.5, gt=0)
    startup_timeout_s: float = Field(default=10.0, gt=0)
    db_concurrency: int = Field(default=30, ge=1, le=36)
    request_timeout_s: float = Field(default=30.0, gt=0)
    lease_s: float = Field(default=30.0, gt=0)
    heartbeat_s: float = Field(default=1.0, ge=0)
    cancel_poll_s: float = Field(default=0.25, ge=0)
    reaper_interval_s: float = Field(default=2.0, gt=0)
    orphan_after_s: float = Field(default=10.0, ge=0)
    max_attempts: int = Field(default=3, ge=1)
    worker_threads: int = Field(default=1, ge=1)
    embedded_worker: bool = True
    queue_poll_max_s: float = Field(default=1.0, gt=0)
    shutdown_timeout_s: float = Field(default=10.0, ge=0)
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    frontend_dir: Path = Field(default_factory=_default_frontend_dir)
    migrations_dir: Path | None = None
    worker_alive_file: Path | None = None
    secret_key: SecretStr | None = None
    cors_origins: Annotated[tuple[str, ...], NoDecode] = ()
    trusted_proxies: Annotated[tuple[str, ...], NoDecode] = ()
    session_ttl_h: float = Field(default=12.0, gt=0)
    signin_link_ttl_h: float = Field(default=24.0, gt=0)
    signin_max_failures: int = Field(default=5, ge=1)
    signin_window_s: float = Field(default=900.0, gt=0)
    quota_active_runs: int = Field(default=20, ge=1)
    quota_stored_mb: float = Field(default=5000.0, gt=0)
    quota_buildings_per_fleet: int = Field(default=20000, ge=1)

    @field_validator("redis_url", "database_schema", "secret_key", mode="before")
    @classmethod
    def _empty_is_none(cls, value: object) -> object:
        return None if value == "" else value

    @model_validator(mode="after")
    def _heartbeat_inside_lease(self) -> Settings:
        if self.heartbeat_s >= self.lease_s:
            raise ValueError(f"DPFLEX_HEARTBEAT_S ({self.heartbeat_s}) must be shorter than "
                             f"DPFLEX_LEASE_S ({self.lease_s}): the lease would lapse "
                             "between two heartbeats")
        return self

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        if isinstance(value, str):
            return tuple(o.strip().rstrip("/") for o in value.split(",") if o.strip())
        return value

    @field_validator("trusted_proxies", mode="before")
    @classmethod
    def _comma_separated_addresses(cls, value: object) -> object:
        if isinstance(value, str):
            value = tuple(a.strip() for a in value.split(",") if a.strip())
        if isinstance(value, (tuple, list)):
            for address in value:
                try:
                    ip_network(str(address), strict=False)
                except ValueError:
                    raise ValueError(f"DPFLEX_TRUSTED_PROXIES: {address!r} is not an IP "
                                     "address or network") from None
        return value

    @property
    def serves_loopback_only(self) -> bool:
        """Whether ``host`` is a loopback address (127.0.0.0/8, ::1 or ``localhost``)."""
        if self.host.strip().lower() == "localhost":
            return True
        try:
            return ip_address(self.host.strip().strip("[]")).is_loopback
        except ValueError:
            return False

    @property
    def upload_limit_bytes(self) -> int:
        """``upload_limit_mb`` in bytes (1 MB = 2^20 bytes)."""
        return int(self.upload_limit_mb * 1024 * 1024)

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    def resolved_migrations_dir(self) -> Path:
        """The Alembic folder: ``migrations_dir``, else the repository's ``migrations/``,
        else ``./migrations``."""
        if self.migrations_dir is not None:
            return self.migrations_dir
        for candidate in (_REPO_ROOT / "migrations", Path.cwd() / "migrations"):
            if (candidate / "env.py").is_file():
                return candidate
        return _REPO_ROOT / "migrations"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings from the environment (cached; tests pass their own)."""
    return Settings()
