"""The layers (docs/architecture.md, Layers) kept apart: the services know nothing of HTTP (the
release service included), the CLI's commands but serve go through the services (not the
API), and only storage encodes and decodes its blobs (the worker, the API and the
figures hand it and get typed arrays)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "backend" / "dpflex"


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


def test_the_services_import_nothing_of_http_nor_of_the_api():
    for path in _modules("services"):
        bad = {
            n
            for n in _imports(path)
            if n.split(".")[0] in ("fastapi", "starlette") or n.startswith(("dpflex.api", ".."))
        }
        assert not bad, f"{path.name} imports {sorted(bad)}"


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
    account_cli = _api(_imports(PACKAGE / "account_cli.py"))
    assert account_cli <= {".api.auth", ".api.auth.accounts"}, sorted(account_cli)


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
