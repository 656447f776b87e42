"""Benchmarks sign in like any client: an admin of ``Local`` created with the command
line (``dpflex users create``, ``dpflex keys create``) on the benchmark's database."""

from __future__ import annotations

import secrets
import subprocess
from pathlib import Path

BENCH_EMAIL = "bench@localhost"


def create_admin(command: list[str], env: dict[str, str], *, cwd: Path | None = None,
                 email: str = BENCH_EMAIL) -> tuple[str, str]:
    """Create an admin with a random password and an admin-scope API key: (password,
    key). ``command`` runs ``dpflex`` (e.g. ``[sys.executable, "-m", "dpflex.cli"]``)."""
    password = secrets.token_urlsafe(18)
    subprocess.run([*command, "users", "create", "--org", "Local", "--email", email,
                    "--role", "admin", "--password-stdin"], input=password + "\n", text=True,
                   env=env, cwd=cwd, check=True, capture_output=True)
    out = subprocess.run([*command, "keys", "create", "--email", email, "--scope", "admin",
                          "--label", "benchmark"], env=env, cwd=cwd, check=True,
                         capture_output=True, text=True)
    return password, out.stdout.strip().splitlines()[-1]
