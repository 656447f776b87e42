"""What the product declares is what it imports, and installs are pinned.

- every third-party module the product (backend/dpflex) imports, at the top of a file or
  inside a function, comes from a distribution its ``dependencies`` declare;
- cvxpy is the benchmark's (the ``bench`` extra), and the product never imports it;
- the wheel holds the product alone (no top-level ``bench`` or ``tools`` package);
- ``constraints.txt`` pins every declared requirement (runtime, dev, bench) with ``==``,
  and ``make install`` and the Dockerfile install through it.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "backend" / "dpflex"
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _top_level_imports(folder: Path) -> set[str]:
    names: set[str] = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"dpflex", "__future__"}


def _names(requirements: list[str]) -> set[str]:
    return {canonicalize_name(Requirement(r).name) for r in requirements}


def test_every_third_party_import_of_the_product_is_a_declared_dependency():
    declared = _names(PROJECT["project"]["dependencies"])
    providers = metadata.packages_distributions()
    imported = _top_level_imports(PACKAGE)
    assert {"numpy", "opendp", "sqlalchemy", "threadpoolctl"} <= imported  # the walk sees them
    undeclared = {m: providers.get(m) for m in imported
                  if not {canonicalize_name(d) for d in providers.get(m, [])} & declared}
    assert not undeclared, f"imported but not in [project].dependencies: {undeclared}"


def test_cvxpy_is_the_benchmarks_extra_and_the_product_never_imports_it():
    assert "cvxpy" not in _names(PROJECT["project"]["dependencies"])
    assert "cvxpy" in _names(PROJECT["project"]["optional-dependencies"]["bench"])
    assert "cvxpy" not in _top_level_imports(PACKAGE)
    assert "cvxpy" in _top_level_imports(ROOT / "bench")


def test_the_wheel_holds_the_product_alone():
    find = PROJECT["tool"]["setuptools"]["packages"]["find"]
    assert find["where"] == ["backend"] and find["include"] == ["dpflex*"]
    assert not (ROOT / "backend" / "bench").exists()


def _pins() -> dict[str, str]:
    pins: dict[str, str] = {}
    for number, line in enumerate((ROOT / "constraints.txt").read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        match = re.fullmatch(r"([A-Za-z0-9._-]+)==([0-9][^\s;]*)", line)
        assert match, f"constraints.txt line {number} is not 'name==version': {line!r}"
        pins[canonicalize_name(match[1])] = match[2]
    return pins


def test_constraints_pin_every_declared_requirement_exactly():
    project = PROJECT["project"]
    extras = project["optional-dependencies"]
    pins = _pins()
    for group, requirements in (("dependencies", project["dependencies"]),
                                ("dev", extras["dev"]), ("bench", extras["bench"])):
        for text in requirements:
            requirement = Requirement(text)
            name = canonicalize_name(requirement.name)
            assert name in pins, f"{group}: {text} has no pin in constraints.txt (make lock)"
            assert requirement.specifier.contains(pins[name], prereleases=True), (
                f"constraints.txt pins {name}=={pins[name]}, outside {text}")


def test_make_install_and_the_dockerfile_install_through_the_constraints():
    makefile = (ROOT / "Makefile").read_text()
    assert "pip install --quiet -c constraints.txt -e '.[dev,bench]'" in makefile
    assert "tools/lock.py dev bench > constraints.txt" in makefile
    assert "pip install -c constraints.txt -e ." in (ROOT / "Dockerfile").read_text()
