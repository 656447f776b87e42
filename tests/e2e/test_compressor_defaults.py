"""Browser test of the organisation's compressor defaults on the Account page (Chromium,
1280x800 and 390x844): none at first, an admin sets two, leaves one empty, the page and
the API then say the same, nothing scrolls sideways."""

from __future__ import annotations

from typing import Any

import pytest

from dashboard_support import VIEWPORT, Server, screenshot

PHONE = {"width": 390, "height": 844}


@pytest.mark.parametrize("sized_page", [VIEWPORT, PHONE], indirect=True,
                         ids=["1280x800", "390x844"])
def test_an_admin_sets_the_compressor_defaults_on_the_account_page(
        sized_page: Any, server: Server) -> None:
    page = sized_page
    width = page.viewport_size["width"]
    minimum_on = 20 if width > 400 else 25
    server.client.patch("/api/organisation/compressor-defaults", json={
        "min_on_minutes": None, "min_off_minutes": None, "max_starts_per_hour": None})
    page.goto("/account")
    page.wait_for_selector("#compressor-panel[data-state=ready]")
    assert "Minimum on none, minimum off none, maximum starts none." in page.inner_text(
        "#compressor-now")
    assert "fleet row" in page.inner_text("#compressor-explanation")
    page.fill("#compressor-min-on-minutes", str(minimum_on))
    page.fill("#compressor-min-off-minutes", "10")
    page.click("#compressor-form button[type=submit]")
    page.wait_for_selector(f"#compressor-now:has-text('Minimum on {minimum_on} min')")
    assert "minimum off 10 min, maximum starts none." in page.inner_text("#compressor-now")
    stored = server.client.get("/api/organisation/compressor-defaults").json()
    assert (stored["min_on_minutes"], stored["min_off_minutes"],
            stored["max_starts_per_hour"]) == (minimum_on, 10.0, None)
    scroll = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll <= width, scroll
    page.locator("#compressor").scroll_into_view_if_needed()
    screenshot(page, f"account_compressor_{width}", full_page=False)
