"""The public page of a live session's link (``/public/live/{token}``): a Jinja2 template
with autoescaping on, so every value the page shows is escaped; the one value marked safe
is the figure's JSON, whose ``<``, ``>`` and ``&`` are written as ``\\u003c`` etc. so it
cannot close its ``<script type="application/json">`` element.

The page shows what is released (the reference so far, as the release page draws it,
with the same script) and public settings only (docs/live.md; docs/privacy.md).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from jinja2 import Environment
from markupsafe import Markup

from .routers.public import BODY_CSS, PAGE_HEAD

REFRESH_S = 60
"""A browser reloads a running session's page this often [s]."""

_TEMPLATE = PAGE_HEAD + """{% if refresh_s %}<meta http-equiv="refresh" content="{{ refresh_s }}">
{% endif %}<title>Live PV reference (differentially private)</title>
<style>
""" + BODY_CSS + """table { border-collapse: collapse; margin: 1rem 0; }
th, td { text-align: left; padding: 0.3rem 0.8rem 0.3rem 0; vertical-align: top;
         overflow-wrap: anywhere; }
#release-chart { min-height: 420px; }
.scope { background: #f3f6f9; padding: 0.8rem; border-left: 4px solid #0072b2; }
</style>
<script src="/vendor/plotly.min.js" defer></script>
<script type="module" src="/js/public-release.js"></script>
</head><body>
<main>
<h1>Live PV reference</h1>
<p>A solar PV series released step by step with differential-privacy noise added, as an
aggregator operates its fleet against it. {% if released %}{{ released }} step{{ "s" if
released != 1 }} released so far.{% else %}Nothing is released yet.{% endif %}</p>
<div id="release-chart" role="img" aria-label="released reference over time [kW]"></div>
<h2>This session</h2>
<table id="live-facts">
{% for label, value in facts %}<tr><th scope="row">{{ label }}</th><td>{{ value }}</td></tr>
{% endfor %}</table>
<p class="scope" id="live-scope">{{ scope }}</p>
<p>Download: <a href="{{ base }}.csv">CSV</a> (timestamp, step, reference_kw) ·
<a href="{{ base }}.json">JSON</a> · <a href="{{ base }}/events">events</a>
(server-sent, one per released step)</p>
</main>
<script type="application/json" id="release-figure">{{ figure_json }}</script>
</body></html>
"""

_ENVIRONMENT = Environment(autoescape=True, keep_trailing_newline=True)
TEMPLATE = _ENVIRONMENT.from_string(_TEMPLATE)


def script_json(value: Any) -> Markup:
    """``value`` as JSON that can stand inside a ``<script>`` element."""
    text = json.dumps(value, allow_nan=False, separators=(",", ":"))
    text = text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    return Markup(text)  # noqa: S704  escaped for a script element just above


def render_live_page(*, base: str, facts: Sequence[tuple[str, str]], scope: str,
                     figure: dict[str, Any], released: int, running: bool) -> str:
    """The page: ``base`` the link's path (for the downloads), ``facts`` the rows of its
    table, ``scope`` the guarantee in plain words, ``figure`` the Plotly figure of the
    released reference; a running session's page reloads every :data:`REFRESH_S`."""
    return TEMPLATE.render(base=base, facts=list(facts), scope=scope,
                           figure_json=script_json(figure), released=released,
                           refresh_s=REFRESH_S if running else None)
