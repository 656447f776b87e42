"""The layers kept apart (docs/architecture.md, Layers). The import-linter contracts of
pyproject.toml (``[tool.importlinter]``, also run by ``make lint``) hold: the core imports
nothing above it, storage only the core and the settings, the services storage, the API and the
commands the services; the figures and io read no database; the account commands never
import the API; the routers import no storage and no other router, and the rest of the
API imports storage only where the contract allows it (wiring the database). Beyond what
contracts can say: the release routers stay thin, only ``dpflex serve`` among the service
commands imports the API, only storage encodes and decodes its blobs (the worker, the API
and the figures hand it and get typed arrays)."""

from __future__ import annotations

import ast
import contextlib
import io
import os
import shutil
import sys
from pathlib import Path

import pytest
from importlinter.cli import lint_imports

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "backend" / "dpflex"


def _imports(path: Path | ast.AST) -> set[str]:
    tree = path if isinstance(path, ast.AST) else ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def _modules(*folders: str) -> list[Path]:
    paths = [p for f in folders for p in sorted((PACKAGE / f).rglob("*.py"))]
    assert paths, folders
    return paths


def _lint_imports(config: Path) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    return code, out.getvalue()


def test_the_import_contracts_hold():
    code, report = _lint_imports(ROOT / "pyproject.toml")
    assert code == 0, report
    assert "Contracts: 11 kept, 0 broken." in report, report


def _broken_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, module: str, code: str
                 ) -> Path:
    """A copy of the package (and pyproject.toml) whose ``module`` (a path under
    dpflex/) ends with ``code``, importable in place of the package."""
    copy = tmp_path / "backend" / "dpflex"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / module).open("a", encoding="utf-8") as f:
        f.write(code)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    monkeypatch.syspath_prepend(str(tmp_path / "backend"))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path / "backend"),
                                                      os.environ.get("PYTHONPATH", "")]))
    for name in [m for m in list(sys.modules) if m.split(".")[0] == "dpflex"]:
        monkeypatch.delitem(sys.modules, name)
    return tmp_path


@pytest.fixture
def broken_figures(tmp_path, monkeypatch):
    """A copy of the package whose figures read storage inside a function."""
    return _broken_copy(tmp_path, monkeypatch, "figures/style.py",
                        "\n\ndef _load():\n    from dpflex.storage import runs  # noqa: F401\n")


def test_the_contracts_see_an_import_inside_a_function(broken_figures):
    code, report = _lint_imports(broken_figures / "pyproject.toml")
    assert code == 1
    assert "dpflex.figures.style -> dpflex.storage.runs" in report, report


def test_a_router_that_imports_storage_breaks_a_contract(tmp_path, monkeypatch):
    copy = _broken_copy(tmp_path, monkeypatch, "api/routers/meta.py",
                        "\nfrom dpflex.storage.database import Database  # noqa: F401,E402\n")
    code, report = _lint_imports(copy / "pyproject.toml")
    assert code == 1
    assert "the routers import no storage: they call the services BROKEN" in report, report
    assert "dpflex.api.routers.meta -> dpflex.storage.database" in report, report


def test_an_api_module_that_imports_storage_breaks_a_contract(tmp_path, monkeypatch):
    copy = _broken_copy(tmp_path, monkeypatch, "api/presenters.py",
                        "\nfrom dpflex.storage.models import RunRow  # noqa: F401,E402\n")
    code, report = _lint_imports(copy / "pyproject.toml")
    assert code == 1
    assert "the API imports storage only to wire the database BROKEN" in report, report
    assert "dpflex.api.presenters -> dpflex.storage.models" in report, report


def test_a_router_that_imports_another_router_breaks_a_contract(tmp_path, monkeypatch):
    copy = _broken_copy(tmp_path, monkeypatch, "api/routers/public.py",
                        "\nfrom .frontend import mount_frontend  # noqa: F401,E402\n")
    code, report = _lint_imports(copy / "pyproject.toml")
    assert code == 1
    assert "the routers are independent of each other BROKEN" in report, report
    assert "dpflex.api.routers.public -> dpflex.api.routers.frontend" in report, report


def test_the_release_service_lives_in_services_and_its_routers_stay_thin():
    """Releases and the budget are services taking plain values (the organisation id, an
    Actor, the base URL): the routers translate HTTP and draw, the service reads and
    writes."""
    assert not (PACKAGE / "api" / "releases.py").exists()
    service = _imports(PACKAGE / "services" / "releases.py")
    assert not {n for n in service if "Request" in n or "Principal" in n}, sorted(service)
    for name in ("releases", "organisation", "privacy"):
        path = PACKAGE / "api" / "routers" / f"{name}.py"
        names = _imports(path)
        assert any(n.startswith("dpflex.services.releases") for n in names), name
        repos = {n for n in names if n.startswith("dpflex.storage.")
                 and n.split(".")[2] in ("releases", "runs", "profiles", "audit")}
        assert not repos, f"{name} imports {sorted(repos)}"
        if name != "organisation":  # it reads the current budget before a patch
            assert "db.read(" not in path.read_text(encoding="utf-8"), name
        assert "db.write(" not in path.read_text(encoding="utf-8"), name


def test_the_cli_loads_the_demo_through_the_service_not_a_router():
    names = _imports(PACKAGE / "service_cli.py")
    assert ".services.demo.load_local_demo" in names
    assert not any("routers" in n for n in names), sorted(names)


def _api(names: set[str]) -> set[str]:
    return {n for n in names if n.lstrip(".").split(".")[0] == "api"
            or n.startswith("dpflex.api")}


def _serves(node: ast.AST) -> bool:
    """``if args.command == "serve":``"""
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and any(isinstance(c, ast.Constant) and c.value == "serve"
                    for c in node.test.comparators))


SERVE_ONLY = {"first_run_link", "_print_first_run_link"}
"""The functions of service_cli that only ``dpflex serve`` calls: they may import the API."""


def test_only_serve_imports_the_api_among_the_service_commands():
    """migrate, load-demo and worker run without importing dpflex.api (the app, its
    auth); serve builds the app and prints the first-run link."""
    tree = ast.parse((PACKAGE / "service_cli.py").read_text(encoding="utf-8"))
    assert not _api(_imports(PACKAGE / "cli.py"))
    seen: set[str] = set()
    for fn in tree.body:
        if isinstance(fn, ast.FunctionDef) and fn.name in SERVE_ONLY:
            seen |= _api(_imports(fn))
            fn.body = []
        elif isinstance(fn, ast.FunctionDef) and fn.name == "run_service_command":
            (serve,) = [n for n in ast.walk(fn) if _serves(n)]
            seen |= _api(_imports(serve))
            assert "_print_first_run_link" in _calls(serve)
            serve.body = []
    assert ".api.app.create_app" in seen  # the rule still sees what serve imports
    # what is left (every other command) neither imports the API nor calls what does
    assert not _api(_imports(tree)), sorted(_api(_imports(tree)))
    assert not SERVE_ONLY & _calls(tree)


def _calls(tree: ast.AST) -> set[str]:
    return {n.func.id for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}


def test_nothing_outside_storage_imports_its_codec():
    """Storage's write side takes arrays and encodes them, as its read side decodes
    them: the worker hands it numpy arrays, not blobs."""
    outside = [p for p in PACKAGE.rglob("*.py") if "storage" not in p.relative_to(PACKAGE).parts]
    assert len(outside) > 50
    for path in outside:
        bad = {n for n in _imports(path) if "codec" in n.split(".")}
        assert not bad, f"{path.relative_to(PACKAGE)} imports {sorted(bad)}"


def test_only_storage_decodes_its_blobs():
    for path in _modules("api", "figures"):
        text = path.read_text(encoding="utf-8")
        names = _imports(path)
        assert not any(n.endswith("codec") or ".codec." in n or n == "zlib" for n in names), path
        assert "frombuffer" not in text and "decode_array" not in text, path


def test_the_live_chart_draws_its_lines_with_the_run_tracking_trace_builder():
    """figures.live draws no trace of its own: PV, reference and fleet power come from
    figures.run.tracking_traces, which the run's tracking figure uses too."""
    live = PACKAGE / "figures" / "live.py"
    names = _imports(live)
    assert ".run.tracking_traces" in names
    assert not any("graph_objects" in n or n.startswith("plotly") for n in names), names
    assert "Scatter(" not in live.read_text(encoding="utf-8")
    tracking = next(n for n in ast.walk(ast.parse((PACKAGE / "figures" / "run.py").read_text(
        encoding="utf-8"))) if isinstance(n, ast.FunctionDef) and n.name == "tracking_figure")
    assert "tracking_traces" in _calls(tracking)
