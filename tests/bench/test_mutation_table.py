"""The mutation score table is what mutation.json gives, and its rows add up."""

import copy
import json
import shlex

import pytest

from bench import mutation_table as mt


def _results():
    return json.loads(mt.RESULTS_JSON.read_text(encoding="utf-8"))


def test_the_committed_table_is_the_one_the_json_gives():
    assert mt.RESULTS_MD.read_text(encoding="utf-8") == mt.table(_results())
    assert mt.main(["--check"]) == 0


def test_every_reviewed_row_accounts_for_every_mutant_it_checked():
    for row in mt.rows(_results()):
        assert row.killed is not None, row.key
        parts = row.killed + (row.equivalent or 0) + (row.other or 0) + row.removed
        assert parts == row.checked, row.key


def test_a_row_whose_parts_do_not_add_up_is_refused():
    results = copy.deepcopy(_results())
    results["thermal"]["outcome"]["killed_after_review"] += 1
    with pytest.raises(ValueError, match="thermal"):
        mt.rows(results)


def test_a_changed_count_changes_the_table_and_the_check_says_so(monkeypatch, tmp_path):
    results = copy.deepcopy(_results())
    results["envelope"]["counts"]["killed"] -= 1
    results["envelope"]["counts"]["survived"] = 1
    assert mt.table(results) != mt.table(_results())
    stale = tmp_path / "mutation.md"
    stale.write_text(mt.table(results), encoding="utf-8")
    monkeypatch.setattr(mt, "RESULTS_MD", stale)
    assert mt.main(["--check"]) == 1


def test_the_command_of_a_row_runs_its_module_with_its_patterns():
    results = _results()
    assert mt.command("thermal", results["thermal"]) == "make mutation MODULES=thermal"
    words = shlex.split(mt.command("ml.rest", results["ml.rest"]))
    assert words[:4] == [".venv/bin/python", "-m", "bench.mutation", "ml"]
    patterns = words[5::2]
    assert words[4::2] == ["--only"] * len(patterns)
    assert patterns and all(p.startswith("dpflex.core.forecast.ml.") for p in patterns)
    assert len(patterns) == len(results["ml.rest"]["only"])
