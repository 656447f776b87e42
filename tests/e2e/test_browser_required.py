"""A missing Chromium skips the browser tests on a developer's machine, fails them in CI."""

from __future__ import annotations

import pytest

from dashboard_support import REQUIRE_BROWSER_ENV, chromium_executable


@pytest.fixture
def no_chromium(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # no chromium on PATH either
    for name in REQUIRE_BROWSER_ENV:
        monkeypatch.delenv(name, raising=False)
    return tmp_path / "no-chromium"


@pytest.mark.parametrize("name", REQUIRE_BROWSER_ENV)
def test_a_missing_chromium_fails_where_a_browser_is_required(no_chromium, monkeypatch, name):
    monkeypatch.setenv(name, "1")
    with pytest.raises(pytest.fail.Exception, match="requires the browser tests"):
        chromium_executable(no_chromium)


@pytest.mark.parametrize("value", [None, "", "0"])
def test_a_missing_chromium_skips_elsewhere(no_chromium, monkeypatch, value):
    if value is not None:
        monkeypatch.setenv("DPFLEX_REQUIRE_BROWSER", value)
    with pytest.raises(pytest.skip.Exception):
        chromium_executable(no_chromium)


def test_chromium_at_the_configured_path_is_used(no_chromium, monkeypatch):
    monkeypatch.setenv("DPFLEX_REQUIRE_BROWSER", "1")
    no_chromium.write_text("")
    assert chromium_executable(no_chromium) == str(no_chromium)
