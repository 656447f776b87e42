"""The Huey queue that carries run ids (never run contents: the run row is the truth)."""

from __future__ import annotations

import logging
from collections.abc import Callable

from huey import Huey, RedisHuey, SqliteHuey
from redis import ConnectionPool

from dpflex.config import Settings

TASK_NAME = "dpflex.run"
FIT_TASK_NAME = "dpflex.fleet_fit"
log = logging.getLogger(__name__)


def create_huey(settings: Settings) -> Huey:
    """RedisHuey when ``settings.redis_url`` is set (connect and read timeouts from
    ``redis_socket_timeout_s``), else SqliteHuey in a local file (waits bounded by the
    SQLite busy timeout)."""
    if settings.redis_url:
        # every socket wait is bounded; a blocking dequeue waits queue_poll_max_s, so the
        # socket read timeout must be longer than that
        socket_timeout_s = max(settings.redis_socket_timeout_s, settings.queue_poll_max_s + 1.0)
        pool = ConnectionPool.from_url(settings.redis_url, socket_timeout=socket_timeout_s,
                                       socket_connect_timeout=settings.redis_socket_timeout_s)
        return RedisHuey(name=settings.queue_name, connection_pool=pool, results=False,
                         blocking=True, read_timeout=settings.queue_poll_max_s)
    path = settings.huey_sqlite_path
    path.parent.mkdir(parents=True, exist_ok=True)
    return SqliteHuey(name=settings.queue_name, filename=str(path), results=False,
                      timeout=settings.sqlite_busy_timeout_s)


class RunQueue:
    """Enqueue run ids; in a worker, ``handler`` processes each one delivered."""

    def __init__(self, huey: Huey) -> None:
        self.huey = huey
        self.handler: Callable[[int], object] | None = None
        self.fit_handler: Callable[[int], object] | None = None

        @huey.task(name=TASK_NAME)  # type: ignore[untyped-decorator]
        def run_task(run_id: int) -> None:
            if self.handler is None:
                raise RuntimeError("this process has no worker: start `dpflex worker`")
            self.handler(int(run_id))

        self._task = run_task

        @huey.task(name=FIT_TASK_NAME)  # type: ignore[untyped-decorator]
        def fit_task(fit_id: int) -> None:
            if self.fit_handler is None:
                raise RuntimeError("this process has no worker: start `dpflex worker`")
            self.fit_handler(int(fit_id))

        self._fit_task = fit_task

    @classmethod
    def from_settings(cls, settings: Settings) -> RunQueue:
        return cls(create_huey(settings))

    @property
    def backend(self) -> str:
        return "redis" if isinstance(self.huey, RedisHuey) else "sqlite"

    def enqueue(self, run_id: int) -> None:
        self._task(int(run_id))

    def enqueue_fit(self, fit_id: int) -> None:
        """Queue a fleet fit job (``dpflex.services.fleet_fits``)."""
        self._fit_task(int(fit_id))

    def pending_count(self) -> int:
        return int(self.huey.pending_count())

    def flush(self) -> None:
        """Drop every message of this queue (tests)."""
        self.huey.flush()

    def close(self) -> None:
        self.huey.storage.close()
