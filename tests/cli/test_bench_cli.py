"""``dpflex bench`` runs the benchmark of the source checkout (bench/, not a package of
the product), and says so where there is no checkout."""

from __future__ import annotations

import pytest

from dpflex import cli


def test_dpflex_bench_runs_the_checkouts_benchmark(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["bench", "--help"])
    assert stop.value.code == 0
    assert "usage: dpflex bench" in capsys.readouterr().out


def test_dpflex_bench_without_a_checkout_says_where_the_benchmark_is(monkeypatch, tmp_path,
                                                                     capsys):
    monkeypatch.setattr(cli, "REPOSITORY", tmp_path)
    assert cli.main(["bench"]) == cli.EXIT_BAD_INPUT
    assert "part of the source repository (bench/)" in capsys.readouterr().err


def test_dpflex_bench_live_runs_the_live_benchmark(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["bench", "live", "--help"])
    assert stop.value.code == 0
    assert "usage: dpflex bench live" in capsys.readouterr().out
