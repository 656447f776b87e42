"""docker-compose.yml and the Dockerfile, checked without a container engine: the compose
file is valid under the Compose Specification JSON schema (tests/data/compose-spec.json,
taken from Docker Compose v2.40.3, see its README), and it says what the service needs."""

from __future__ import annotations

import copy
import json
import os
import re
import secrets
import shlex
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
import yaml

from dpflex.cli import _parser
from dpflex.config import Settings
from service_support import free_port, wait_healthy

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "tests" / "data" / "compose-spec.json").read_text())


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _errors(document: dict) -> list[str]:
    validator = jsonschema.Draft7Validator(SCHEMA)
    return [f"{'/'.join(map(str, e.path))}: {e.message}" for e in validator.iter_errors(document)]


def test_the_vendored_schema_is_the_compose_specification():
    assert SCHEMA["title"] == "Compose Specification"
    assert SCHEMA["$id"] == "compose_spec.json"
    jsonschema.Draft7Validator.check_schema(SCHEMA)


def test_docker_compose_yml_is_valid_under_the_compose_specification(compose):
    assert _errors(compose) == []


def test_the_schema_rejects_what_compose_would_reject(compose):
    broken = copy.deepcopy(compose)
    broken["services"]["api"]["healthcheck"]["every"] = "10s"
    assert any("every" in e for e in _errors(broken))
    broken = copy.deepcopy(compose)
    broken["services"]["worker"]["depends_on"]["api"]["condition"] = "when_ready"
    assert _errors(broken)


def test_api_and_worker_share_one_image_and_the_data_volume(compose):
    services = compose["services"]
    api, worker = services["api"], services["worker"]
    assert api["build"]["dockerfile"] == "Dockerfile"
    assert (ROOT / api["build"]["context"] / "Dockerfile").is_file()
    assert api["image"] == worker["image"]
    assert "build" not in worker  # the worker runs the image the api service builds
    for service in (api, worker):
        assert "dpflex-data:/app/data" in service["volumes"]
    assert "dpflex-data" in compose["volumes"]
    assert worker["depends_on"]["api"]["condition"] == "service_healthy"


def test_every_service_has_a_health_check_and_scale_out_services_have_profiles(compose):
    services = compose["services"]
    for name, service in services.items():
        assert service["healthcheck"]["test"], name
    assert services["postgres"]["profiles"] == ["postgres"]
    assert services["redis"]["profiles"] == ["redis"]
    assert "profiles" not in services["api"] and "profiles" not in services["worker"]
    for name in ("postgres", "redis"):  # optional dependencies: absent profile is fine
        assert services["api"]["depends_on"][name]["required"] is False


def test_the_environment_names_only_real_settings(compose):
    fields = {f"DPFLEX_{name.upper()}" for name in Settings.model_fields}
    for name in ("api", "worker"):
        env = compose["services"][name]["environment"]
        unknown = {k for k in env if k.startswith("DPFLEX_")} - fields
        assert not unknown, unknown
    dockerfile = (ROOT / "Dockerfile").read_text()
    for var in re.findall(r"\b(DPFLEX_[A-Z_]+)=", dockerfile):
        assert var in fields, var


def _dpflex_commands(command: list[str] | str) -> list[list[str]]:
    text = command if isinstance(command, str) else shlex.join(command)
    if isinstance(command, list) and command[:2] == ["sh", "-c"]:
        text = command[2]
    parts = [shlex.split(p) for p in re.split(r"&&|;", text)]
    return [[w for w in p if w != "exec"] for p in parts if "dpflex" in p]


def test_the_commands_are_dpflex_commands_that_parse(compose):
    parser = _parser()
    seen = set()
    for name in ("api", "worker"):
        for argv in _dpflex_commands(compose["services"][name]["command"]):
            assert argv[0] == "dpflex"
            args = parser.parse_args(argv[1:])
            seen.add(args.command)
    assert {"migrate", "serve", "worker"} <= seen
    api_serve = _dpflex_commands(compose["services"]["api"]["command"])[-1]
    assert "--no-worker" in api_serve


def test_the_dockerfile_copies_the_project_and_installs_it():
    dockerfile = (ROOT / "Dockerfile").read_text()
    for line in dockerfile.splitlines():
        if line.startswith("COPY "):
            for source in line.split()[1:-1]:
                assert (ROOT / source).exists(), source
    assert "pip install -c constraints.txt -e ." in dockerfile and "HEALTHCHECK" in dockerfile
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".venv", ".git", "data"} <= set(ignored)
    for needed in ("backend", "migrations", "alembic.ini", "pyproject.toml", "constraints.txt"):
        assert needed not in ignored


# --- the container refuses to start without a secret key --------------------------------

def _dockerfile_env() -> dict[str, str]:
    lines = (ROOT / "Dockerfile").read_text().splitlines()
    code = "\n".join(x for x in lines if not x.lstrip().startswith("#"))
    return dict(re.findall(r"\b(DPFLEX_[A-Z_]+)=(\S+)", code))


def _dockerfile_cmd() -> list[str]:
    line = next(x for x in (ROOT / "Dockerfile").read_text().splitlines()
                if x.startswith("CMD "))
    return json.loads(line.removeprefix("CMD "))


def _container_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    """The image's environment, with the data paths and the port moved to this test."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DPFLEX_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env |= _dockerfile_env()
    env |= {"DPFLEX_DATABASE_URL": f"sqlite:///{tmp_path / 'dpflex.sqlite3'}",
            "DPFLEX_HUEY_SQLITE_PATH": str(tmp_path / "huey.sqlite3"),
            "DPFLEX_PORT": str(free_port()), **extra}
    return env


def test_the_image_listens_on_all_interfaces_and_bakes_in_no_secret():
    env = _dockerfile_env()
    assert env["DPFLEX_HOST"] == "0.0.0.0"
    assert "DPFLEX_SECRET_KEY" not in env


def test_the_images_command_refuses_to_start_without_a_secret_key(tmp_path):
    cmd = _dockerfile_cmd()
    assert cmd[:2] == ["sh", "-c"] and "dpflex serve" in cmd[2]
    done = subprocess.run(cmd, env=_container_env(tmp_path), capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)  # the timeout guards a broken check only
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "DPFLEX_SECRET_KEY" in done.stderr and "serving on 0.0.0.0" in done.stderr


def test_the_images_command_serves_with_a_secret_key(tmp_path):
    env = _container_env(tmp_path, DPFLEX_SECRET_KEY=secrets.token_urlsafe(32))
    proc = subprocess.Popen(_dockerfile_cmd(), env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        took_s = wait_healthy(f"http://127.0.0.1:{env['DPFLEX_PORT']}", proc)
        print(f"the image's command answered health 200 after {took_s:.1f} s")
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_compose_requires_the_secret_key_for_api_and_worker(compose, tmp_path):
    required = re.compile(r"\$\{DPFLEX_SECRET_KEY:\?[^}]+\}")
    for name in ("api", "worker"):
        value = compose["services"][name]["environment"]["DPFLEX_SECRET_KEY"]
        assert required.fullmatch(value), (name, value)  # compose stops when it is unset
    command = compose["services"]["api"]["command"]
    assert "--host 0.0.0.0" in command[2]
    done = subprocess.run(command, env=_container_env(tmp_path), capture_output=True,
                          text=True, cwd=tmp_path, timeout=120)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "DPFLEX_SECRET_KEY" in done.stderr
