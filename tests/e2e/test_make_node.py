"""``make test`` installs Debian's nodejs and npm where npm is missing (the JavaScript
lint needs them), as root or with sudo, as it installs chromium for the browser tests; it
leaves a machine that has npm alone. Run with a PATH of stand-ins (``id``, ``apt-get``,
``sudo``, ``npm``) that write down how they were called."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAKE = shutil.which("make")


def _stand_in(folder: Path, name: str, body: str) -> None:
    path = folder / name
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(0o755)


def _make_node(tmp_path: Path, *, uid: int, sudo: bool = False, npm: bool = False
               ) -> tuple[subprocess.CompletedProcess[str], list[str]]:
    bin_dir, calls = tmp_path / "bin", tmp_path / "calls"
    bin_dir.mkdir()
    _stand_in(bin_dir, "id", f"echo {uid}")
    _stand_in(bin_dir, "apt-get", f'echo "apt-get $*" >> {calls}')
    if sudo:
        _stand_in(bin_dir, "sudo", f'echo "sudo $*" >> {calls}\n[ "$1" = -n ] && shift\n'
                                   '[ "$1" = true ] && exit 0\nexec /usr/bin/env "$@"')
    if npm:
        _stand_in(bin_dir, "npm", f'echo "npm $*" >> {calls}')
    assert MAKE is not None
    done = subprocess.run([MAKE, "--no-print-directory", "-C", str(ROOT), "node"],
                          env={"PATH": str(bin_dir)}, capture_output=True, text=True,
                          timeout=60)
    return done, calls.read_text().splitlines() if calls.exists() else []


pytestmark = pytest.mark.skipif(MAKE is None, reason="no make on PATH")


def test_root_without_npm_installs_debians_nodejs_and_npm(tmp_path):
    done, calls = _make_node(tmp_path, uid=0)
    assert done.returncode == 0, done.stderr
    assert calls == ["apt-get update -qq", "apt-get install -y -qq nodejs npm"], calls


def test_a_user_with_sudo_installs_them_through_sudo(tmp_path):
    done, calls = _make_node(tmp_path, uid=1000, sudo=True)
    assert done.returncode == 0, done.stderr
    assert calls[0] == "sudo -n true", calls
    assert [c for c in calls if c.startswith("sudo ") and "apt-get install" in c] == [
        "sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm"], calls
    assert calls[-1] == "apt-get install -y -qq nodejs npm", calls


def test_without_root_or_sudo_it_says_what_the_lint_needs(tmp_path):
    done, calls = _make_node(tmp_path, uid=1000)
    assert done.returncode == 0, done.stderr
    assert calls == [], calls
    assert "needs Node.js 20+ and npm" in done.stdout, done.stdout


def test_a_machine_with_npm_is_left_alone(tmp_path):
    done, calls = _make_node(tmp_path, uid=0, npm=True)
    assert done.returncode == 0, done.stderr
    assert calls == [] and done.stdout == "", (calls, done.stdout)


def test_the_lint_installs_node_before_npm_ci():
    makefile = (ROOT / "Makefile").read_text()
    rule = makefile.split("\n$(NODE_STAMP):", 1)[1].split("\n", 1)[0]
    assert rule.split("|", 1)[1].split() == ["node"], rule
