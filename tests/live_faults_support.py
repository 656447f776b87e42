"""Processes the live reliability tests kill and start again (tests/plant): ``dpflex
serve`` and ``dpflex worker`` on a given database and port, so that a new one takes over
the same session, and the rows of a session's steps, commands and spends as stored."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import text

from dashboard_support import dpflex_command
from dpflex.config import Settings
from dpflex.storage.database import Database
from service_support import bearer, free_port, settings_env, wait_healthy


class Service:
    """``dpflex serve`` (``worker=False``: ``dpflex worker``) on ``settings``; the API's
    port is kept across restarts, so a plant goes on talking to the next one."""

    def __init__(self, settings: Settings, key: str, folder: Path, *, worker: bool = False,
                 port: int | None = None, name: str = "serve") -> None:
        self.settings = settings
        self.key = key
        self.folder = folder
        self.worker = worker
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.name = name
        self.starts = 0
        self.process: subprocess.Popen[bytes] | None = None
        self.client = httpx.Client(base_url=self.url, timeout=30, headers=bearer(key),
                                   limits=httpx.Limits(keepalive_expiry=1.0))

    def start(self) -> Service:
        self.starts += 1
        env = settings_env(self.settings, host="127.0.0.1", port=self.port)
        log = open(self.folder / f"{self.name}-{self.starts}.log", "wb")  # noqa: SIM115
        command = ["worker"] if self.worker else ["serve", "--log-level", "warning"]
        self.process = subprocess.Popen([*dpflex_command(), *command], env=env, stdout=log,
                                        stderr=subprocess.STDOUT, cwd=self.folder)
        log.close()
        if not self.worker:
            wait_healthy(self.url, self.process)
        else:
            self._wait_ticking()
        return self

    def _wait_ticking(self, timeout_s: float = 300) -> None:
        """Until the worker's live ticker runs (a hang guard: a worker's start-up on a
        loaded 2-core machine has taken 20 s, and a session created before that had its
        first steps missed)."""
        assert self.process is not None
        path = self.folder / f"{self.name}-{self.starts}.log"
        deadline = time.monotonic() + timeout_s
        while "live ticker of" not in path.read_text(errors="replace"):
            if self.process.poll() is not None:
                raise RuntimeError(f"dpflex worker exited with {self.process.returncode}: "
                                   f"{self.log()}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"dpflex worker did not start: {self.log()}")
            time.sleep(0.1)

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def kill(self) -> None:
        """SIGKILL: nothing is cleaned up, no lease given back."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=30)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)
        self.client.close()

    def log(self) -> str:
        return "\n".join((self.folder / f"{self.name}-{i}.log").read_text(errors="replace")
                         [-3000:] for i in range(1, self.starts + 1))


def stored(settings: Settings, sql: str, **params: Any) -> list[dict[str, Any]]:
    """The rows of a query on the session's database, as dicts."""
    db = Database.from_settings(settings)
    try:
        with db.read() as session:
            return [dict(r._mapping) for r in session.execute(text(sql), params)]
    finally:
        db.dispose()
