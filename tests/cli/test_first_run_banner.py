"""`dpflex serve` on a database without users prints the one-time sign-in link last: after
uvicorn's start-up lines, set apart by blank lines and rules, with the port it serves on."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import httpx

from dashboard_support import dpflex_command
from dpflex.service_cli import BANNER_RULE, first_run_banner
from dpflex.storage import migrate
from service_support import free_port, settings_env, sqlite_settings


def test_the_banner_sets_the_link_apart() -> None:
    text = first_run_banner("http://127.0.0.1:8001/api/session/link/abc", "admin@localhost", 24)
    lines = text.split("\n")
    at = lines.index("    http://127.0.0.1:8001/api/session/link/abc")
    assert lines[at - 1] == "" and lines[at + 1] == ""
    assert lines[at + 2] == BANNER_RULE and BANNER_RULE in lines[:at]
    assert text.startswith("\n\n") and "valid 24 h" in text and "set a password" in text


def test_serve_prints_the_link_after_uvicorn_has_started(tmp_path: Path) -> None:
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    port = free_port()
    log = tmp_path / "serve.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([*dpflex_command(), "serve", "--port", str(port)],
                                env=settings_env(settings), stdout=out,
                                stderr=subprocess.STDOUT, cwd=tmp_path)
        try:
            deadline = time.monotonic() + 120  # a hang guard, not a speed claim
            while BANNER_RULE not in log.read_text() or log.read_text().count(BANNER_RULE) < 2:
                assert proc.poll() is None, log.read_text()
                assert time.monotonic() < deadline, log.read_text()
                time.sleep(0.1)
            text = log.read_text()
            link = f"http://127.0.0.1:{port}/api/session/link/"
            assert text.index("Uvicorn running on") < text.index(BANNER_RULE), text
            assert f"    {link}" in text
            token = text.split(link, 1)[1].split()[0]
            landed = httpx.get(f"{link}{token}", follow_redirects=False, timeout=30)
            assert landed.status_code == 303
            assert landed.headers["location"] == "/account?welcome=1"
        finally:
            proc.terminate()
            proc.wait(timeout=30)
