"""The dashboard's JavaScript is linted by ``make lint``: eslint (pinned by
package-lock.json, installed by ``npm ci`` on ``make install``) over ``frontend/`` with
the flat config ``eslint.config.js``; the tree passes it, and the config catches what it
is there for (``==``, a ``let`` never reassigned). The eslint runs skip where Node's
packages are not installed (no npm on this machine: ``make lint`` says so)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ESLINT = ROOT / "node_modules" / ".bin" / "eslint"


def test_make_lint_runs_eslint_installed_by_npm_ci():
    makefile = (ROOT / "Makefile").read_text()
    lint = makefile.split("\nlint:", 1)[1].split("\n\n", 1)[0]
    assert "npx --no-install eslint frontend" in lint
    assert "$(NODE_STAMP)" in lint.splitlines()[0]
    assert "npm ci" in makefile.split("$(NODE_STAMP): package.json package-lock.json", 1)[1]
    assert "$(NODE_STAMP)" in makefile.split("\ninstall:", 1)[1].split("\n\n", 1)[0]
    assert (ROOT / "eslint.config.js").is_file()


def test_the_lock_pins_the_versions_package_json_names():
    wanted = json.loads((ROOT / "package.json").read_text())["devDependencies"]
    lock = json.loads((ROOT / "package-lock.json").read_text())
    assert lock["packages"][""]["devDependencies"] == wanted
    for name, version in wanted.items():
        assert lock["packages"][f"node_modules/{name}"]["version"] == version, name


def _eslint(*args: str, text: str | None = None) -> subprocess.CompletedProcess[str]:
    if not ESLINT.exists() or shutil.which("node") is None:
        pytest.skip("eslint is not installed (make install runs npm ci where npm is on PATH)")
    return subprocess.run([str(ESLINT), *args], cwd=ROOT, input=text, capture_output=True,
                          text=True, timeout=300, check=False)


def test_the_dashboard_passes_eslint():
    done = _eslint("frontend")
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_config_refuses_loose_equality_and_a_let_never_reassigned():
    # linted as if it were a file of the dashboard, without writing one there
    done = _eslint("--stdin", "--stdin-filename", "frontend/js/probe.js",
                   text="export function f(a) {\n  let b = 2;\n  return a == b;\n}\n")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "eqeqeq" in done.stdout and "prefer-const" in done.stdout, done.stdout
