"""`dpflex serve` on anything but loopback needs DPFLEX_SECRET_KEY (at least 32
characters): without it, it exits 2 with a message saying so, before it listens."""

from __future__ import annotations

import subprocess
from pathlib import Path

import httpx
import pytest

from dashboard_support import dpflex_command
from dpflex.config import Settings
from dpflex.storage import migrate
from service_support import free_port, settings_env, sqlite_settings, wait_healthy

GOOD_KEY = "k" * 40


def _env(tmp_path: Path, **overrides: object) -> dict[str, str]:
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    return settings_env(settings, port=free_port(), **overrides)


def _serve(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    # the timeout only guards against a broken check that starts serving
    return subprocess.run([*dpflex_command(), "serve", "--log-level", "warning", *args],
                          env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("host", ["0.0.0.0", "::"])
def test_serve_on_all_interfaces_without_a_secret_key_exits_2(tmp_path, host):
    done = _serve(_env(tmp_path), "--host", host)
    assert done.returncode == 2, done.stderr
    assert "DPFLEX_SECRET_KEY" in done.stderr and "is not set" in done.stderr
    assert f"serving on {host}" in done.stderr


def test_a_short_secret_key_is_refused_too(tmp_path):
    done = _serve(_env(tmp_path, host="0.0.0.0", secret_key="short-secret"))
    assert done.returncode == 2, done.stderr
    assert "has 12 characters" in done.stderr and "at least 32" in done.stderr


def test_serve_on_all_interfaces_with_a_secret_key_serves(tmp_path):
    env = _env(tmp_path, host="0.0.0.0", secret_key=GOOD_KEY)
    proc = subprocess.Popen([*dpflex_command(), "serve", "--no-worker", "--log-level", "warning"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{env['DPFLEX_PORT']}"
        wait_healthy(url, proc)
        assert httpx.get(f"{url}/api/health").status_code == 200
    finally:
        proc.terminate()
        proc.wait(timeout=30)


@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("127.8.9.10", True), ("::1", True), ("[::1]", True),
    ("localhost", True), ("0.0.0.0", False), ("::", False), ("192.168.1.20", False),
    ("10.0.0.1", False), ("dpflex.example", False), ("", False),
])
def test_which_hosts_count_as_loopback(host, loopback):
    assert Settings(host=host).serves_loopback_only is loopback


def test_the_secret_key_is_never_shown_in_the_settings():
    settings = Settings(secret_key=GOOD_KEY)
    assert GOOD_KEY not in repr(settings) and GOOD_KEY not in str(settings.model_dump())
    assert settings.secret_key is not None
    assert settings.secret_key.get_secret_value() == GOOD_KEY
    assert Settings(secret_key="").secret_key is None
