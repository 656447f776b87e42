"""The HTML pages the API serves itself (the public release and live pages and their 404s,
the sign-in link refusal, the API docs, the placeholder dashboard), from the
Jinja2 templates of ``page_templates/``: every value is HTML-escaped (autoescape on for
every template, whatever its name), a missing value is an error, and JSON embedded in a
page goes through ``tojson`` (``<``, ``>``, ``&`` and ``'`` written as ``\\u`` escapes, so
it can never close its ``<script>`` element)."""

from __future__ import annotations

from functools import cache
from typing import Any

from jinja2 import Environment, PackageLoader, StrictUndefined


@cache
def environment() -> Environment:
    env = Environment(
        loader=PackageLoader("dpflex.api", "page_templates"),
        autoescape=True,
        undefined=StrictUndefined,
        keep_trailing_newline=True,
    )
    # the figure is JSON for JSON.parse: no NaN or Infinity, compact
    env.policies["json.dumps_kwargs"] = {"allow_nan": False, "separators": (",", ":")}
    return env


def render_page(name: str, **values: Any) -> str:
    """The page of template ``name`` with ``values`` (each escaped where it is written)."""
    return environment().get_template(name).render(**values)
