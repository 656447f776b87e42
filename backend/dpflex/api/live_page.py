"""The public page of a live session's link (``/public/live/{token}``) and its 404, from
the autoescaping templates of :mod:`dpflex.api.pages` (``public_live.html``,
``public_live_not_found.html``).

The page shows what is released (the reference so far, as the release page draws it,
with the same script) and public settings only (docs/live.md; docs/privacy.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .pages import render_page

REFRESH_S = 60
"""A browser reloads a running session's page this often [s]."""


def render_live_page(*, base: str, facts: Sequence[tuple[str, str]], scope: str,
                     figure: dict[str, Any], released: int, running: bool) -> str:
    """The page: ``base`` the link's path (for the downloads), ``facts`` the rows of its
    table, ``scope`` the guarantee in plain words, ``figure`` the Plotly figure of the
    released reference; a running session's page reloads every :data:`REFRESH_S`."""
    return render_page("public_live.html", base=base, facts=list(facts), scope=scope,
                       figure=figure, released=released,
                       refresh_s=REFRESH_S if running else None)


def render_live_not_found(detail: str) -> str:
    """The 404 page of a link that leads nowhere."""
    return render_page("public_live_not_found.html", detail=detail)
