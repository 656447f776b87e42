"""``--location LAT,LON`` is read by one function (:func:`dpflex.text.parse_location`)
for ``dpflex privacy calibrate``, ``dpflex simulate`` and ``dpflex sources``: each command
says, naming ``--location``, what is wrong (not two parts, not numbers, a latitude or
longitude out of range), exits 2 and stores nothing."""

from __future__ import annotations

import os

import pytest

from dpflex.cli import main
from dpflex.text import parse_location

BAD = [
    ("40", "must be LAT,LON in degrees (e.g. 39.74,-105.18), got '40'"),
    ("1,2,3", "must be LAT,LON in degrees (e.g. 39.74,-105.18), got '1,2,3'"),
    ("north,east", "must be LAT,LON in degrees (e.g. 39.74,-105.18): two numbers, got "
                   "'north,east'"),
    ("91,0", "latitude must lie in [-90, 90] degrees, got '91'"),
    ("nan,0", "latitude must lie in [-90, 90] degrees, got 'nan'"),
    ("40, -181", "longitude must lie in [-180, 180] degrees, got '-181'"),
]


def test_parse_location_reads_lat_lon_in_degrees():
    assert parse_location("39.74,-105.18") == (39.74, -105.18)
    assert parse_location(" -90 , 180 ") == (-90.0, 180.0)
    for text, message in BAD:
        with pytest.raises(ValueError) as err:
            parse_location(text)
        assert str(err.value) == message


@pytest.mark.parametrize(("text", "message"), BAD)
def test_privacy_calibrate_names_the_option_and_says_what_is_wrong(capsys, text, message):
    assert main(["privacy", "calibrate", "--epsilon-per-day", "1", "--delta", "1e-6",
                 "--sensitivity-kw", "1", "--step-minutes", "10", "--location", text,
                 "--date", "2016-07-15"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert f"error: --location: {message}" in captured.err


def test_simulate_names_the_option_and_says_what_is_wrong(capsys, tmp_path):
    with pytest.raises(SystemExit) as code:
        main(["simulate", "--fleet", str(tmp_path / "f.csv"), "--profile",
              str(tmp_path / "p.csv"), "--out", str(tmp_path / "out"),
              "--epsilon", "1", "--sensitivity-kw", "1", "--location", "91,0"])
    assert code.value.code == 2
    assert "--location: latitude must lie in [-90, 90] degrees, got '91'" in (
        capsys.readouterr().err)


@pytest.fixture
def local_db(tmp_path, monkeypatch):
    from dpflex.config import get_settings
    from service_support import create_key, migrated_settings, settings_env

    with migrated_settings("sqlite", tmp_path) as settings:
        create_key(settings)  # Local, its default source and its admin
        for name in [k for k in os.environ if k.startswith("DPFLEX_")]:
            monkeypatch.delenv(name)
        for name, value in settings_env(settings).items():
            if name.startswith("DPFLEX_"):
                monkeypatch.setenv(name, value)
        get_settings.cache_clear()
        yield settings
        get_settings.cache_clear()


def test_sources_name_the_option_and_say_what_is_wrong(local_db, capsys):
    for text, message in BAD:
        assert main(["sources", "create", "--org", "Local", "--name", "B",
                     "--sensitivity-kw", "1", "--location", text]) == 2
        captured = capsys.readouterr()
        assert f"error: --location: {message}" in captured.err, (text, captured.err)
    assert main(["sources", "list", "--org", "Local"]) == 0
    assert '"name": "B"' not in capsys.readouterr().out  # nothing stored
    assert main(["sources", "create", "--org", "Local", "--name", "B",
                 "--sensitivity-kw", "1", "--location", "39.74,-105.18"]) == 0
    assert "at 39.74,-105.18" in capsys.readouterr().out
