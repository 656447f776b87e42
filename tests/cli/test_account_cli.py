"""`dpflex users create`, `dpflex keys create/revoke` on a migrated database, and the
first run: `dpflex serve` on a database without users prints a one-time sign-in link that
signs the admin of Local in (and the dashboard works after following it)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from dpflex.storage import migrate
from service_support import free_port, settings_env, sqlite_settings, wait_healthy

PASSWORD = "a long enough password"
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def env(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    return settings, settings_env(settings)


def _dpflex(env, *args, stdin=None):
    return subprocess.run([sys.executable, "-m", "dpflex.cli", *args], env=env, input=stdin,
                          capture_output=True, text=True, timeout=120)


def _serve(env, port, log):
    return subprocess.Popen([sys.executable, "-m", "dpflex.cli", "serve", "--no-worker",
                             "--port", str(port), "--log-level", "warning"], env=env,
                            stdout=log, stderr=subprocess.STDOUT)


def _stop(proc):
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def test_users_and_keys_from_the_command_line_work_against_the_api(env, tmp_path):
    settings, environ = env
    made = _dpflex(environ, "users", "create", "--org", "Acme", "--email", "Ops@Acme.example",
                   "--role", "operator", "--password-stdin", stdin=PASSWORD + "\n")
    assert made.returncode == 0, made.stderr
    assert "ops@acme.example" in made.stdout and "new organisation" in made.stdout
    again = _dpflex(environ, "users", "create", "--org", "Acme", "--email", "ops@acme.example",
                    "--role", "viewer")
    assert again.returncode == 2 and "already exists" in again.stderr
    too_high = _dpflex(environ, "keys", "create", "--email", "ops@acme.example",
                       "--scope", "admin")
    assert too_high.returncode == 2 and "cannot be above" in too_high.stderr
    created = _dpflex(environ, "keys", "create", "--email", "ops@acme.example",
                      "--scope", "operate", "--expires-days", "30")
    assert created.returncode == 0, created.stderr
    key = created.stdout.strip().splitlines()[-1]
    assert re.fullmatch(r"dpf_[0-9a-f]{12}_[A-Za-z0-9_-]{32}", key)
    port = free_port()
    log = (tmp_path / "serve.log").open("wb")
    proc = _serve(environ, port, log)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(base, proc)
        auth = {"Authorization": f"Bearer {key}"}
        me = httpx.get(f"{base}/api/session", headers=auth, timeout=10).json()
        assert me["organisation"]["name"] == "Acme" and me["scope"] == "operate"
        signed_in = httpx.post(f"{base}/api/session", timeout=30,
                               json={"email": "ops@acme.example", "password": PASSWORD})
        assert signed_in.status_code == 200
        revoked = _dpflex(environ, "keys", "revoke", key.split("_")[1])
        assert revoked.returncode == 0, revoked.stderr
        assert httpx.get(f"{base}/api/session", headers=auth, timeout=10).status_code == 401
    finally:
        _stop(proc)
        log.close()
    assert _dpflex(environ, "keys", "revoke", "0" * 12).returncode == 2


def test_a_short_password_is_refused_and_nothing_is_created(env):
    _, environ = env
    r = _dpflex(environ, "users", "create", "--org", "Acme", "--email", "a@acme.example",
                "--role", "admin", "--password-stdin", stdin="short\n")
    assert r.returncode == 2 and "at least" in r.stderr
    assert _dpflex(environ, "keys", "create", "--email", "a@acme.example",
                   "--scope", "read").returncode == 2


def test_first_serve_prints_a_one_time_link_that_signs_the_admin_in(env, tmp_path):
    settings, environ = env
    environ = {**environ, "DPFLEX_FRONTEND_DIR": str(REPO / "frontend")}
    port = free_port()
    log_path = tmp_path / "serve.log"
    log = log_path.open("wb")
    proc = _serve(environ, port, log)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(base, proc)
        deadline = time.monotonic() + 30
        while "/api/session/link/" not in log_path.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        printed = log_path.read_text()
        links = re.findall(rf"http://127\.0\.0\.1:{port}/api/session/link/\S+", printed)
        assert len(links) == 1, printed
        assert "admin@localhost" in printed and "24 h" in printed
        with httpx.Client(timeout=10) as browser:
            assert browser.get(f"{base}/api/runs").status_code == 401
            followed = browser.get(links[0], follow_redirects=True)
            assert followed.status_code == 200 and "<script" in followed.text  # dashboard
            me = browser.get(f"{base}/api/session").json()
            assert me["user"]["email"] == "admin@localhost" and me["user"]["role"] == "admin"
            assert browser.get(f"{base}/api/runs").status_code == 200
        with httpx.Client(timeout=10) as other:
            assert other.get(links[0], follow_redirects=False).status_code == 401  # one time
    finally:
        _stop(proc)
        log.close()
