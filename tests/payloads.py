"""Hostile strings shared by the hardening tests (importable as `payloads`)."""

from __future__ import annotations

UNSAFE_BUILDING_IDS = {
    "equals-hyperlink": '=HYPERLINK("http://evil.example/?leak="&A1,"x")',
    "plus-dde": "+cmd|' /C calc'!A0",
    "minus": "-2+3",
    "at": "@SUM(1)",
    "html-link": "<a href=//evil>x</a>",
    "html-img": "<img src=x onerror=alert(1)>",
}
"""Building ids a spreadsheet would run as a formula, or a page would render as markup:
every upload path must refuse them."""

HTML_NAMES = {
    "img": "<img src=x onerror=window.__pwned=1>",
    "link": '<a href="//evil.example">x</a>',
}
"""Free-text names (fleets, profiles) that must stay text wherever they are shown."""
