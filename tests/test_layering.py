"""The layers of issue 12, section 4, kept apart: the services know nothing of HTTP, the
CLI's load-demo goes through the service (not a router), and only storage decodes its
blobs (the API and the figures get typed arrays)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "backend" / "dpflex"


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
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


def test_the_cli_loads_the_demo_through_the_service_not_a_router():
    names = _imports(PACKAGE / "service_cli.py")
    assert ".services.demo.load_demo" in names
    assert not any("routers" in n for n in names), sorted(names)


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
