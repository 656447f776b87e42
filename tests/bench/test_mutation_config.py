"""`make mutation`'s configuration points at real modules and real tests."""

import tomllib

import pytest

from bench.mutation import REPO, TARGETS, work_folder


@pytest.mark.parametrize("name", list(TARGETS))
def test_each_target_mutates_one_existing_module_against_existing_tests(name, tmp_path):
    target = TARGETS[name]
    assert (REPO / "backend" / target.source).is_file()
    files = [t for t in target.tests if not t.startswith("-")]
    assert files and all((REPO / t).is_file() for t in files)
    folder = work_folder(name, target, root=tmp_path)
    config = tomllib.loads((folder / "pyproject.toml").read_text())
    assert config["tool"]["mutmut"]["only_mutate"] == [f"src/{target.source}"]
    assert config["tool"]["mutmut"]["pytest_add_cli_args_test_selection"] == list(target.tests)
    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert config["tool"]["pytest"]["ini_options"]["pythonpath"] == project["tool"]["pytest"][
        "ini_options"]["pythonpath"]
    assert (folder / "src" / target.source).resolve() == REPO / "backend" / target.source
    assert (folder / "tests" / "factories.py").is_file()
