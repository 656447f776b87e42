"""The plant is a client of the API (docs/live.md): the import contract of pyproject.toml
keeps it to the core and io, and sees an import of the server's insides even inside a
function."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import sys
from pathlib import Path

from importlinter.cli import lint_imports

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "backend" / "dpflex"


def _lint(config: Path) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    return code, out.getvalue()


def test_a_plant_reading_storage_breaks_the_contract(tmp_path, monkeypatch):
    copy = tmp_path / "backend" / "dpflex"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / "plant" / "thermostat.py").open("a", encoding="utf-8") as f:
        f.write("\n\ndef _load():\n    from dpflex.storage import runs  # noqa: F401\n")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    monkeypatch.syspath_prepend(str(tmp_path / "backend"))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path / "backend"),
                                                      os.environ.get("PYTHONPATH", "")]))
    for name in [m for m in list(sys.modules) if m.split(".")[0] == "dpflex"]:
        monkeypatch.delitem(sys.modules, name)
    code, report = _lint(tmp_path / "pyproject.toml")
    assert code == 1
    assert "the plant talks to the server over HTTP only" in report, report
    assert "dpflex.plant.thermostat -> dpflex.storage.runs" in report, report
