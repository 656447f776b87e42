"""User strings (building ids, profile names) reach a Plotly figure only as plain text:
Plotly.js renders names, titles and hover text as HTML-ish markup, so a name holding
``<a href>`` would become a live link in a legend."""

from __future__ import annotations

import html
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from dpflex.figures import profile_figure, profile_title, temperature_figure
from dpflex.figures.style import plain_text
from payloads import HTML_NAMES, UNSAFE_BUILDING_IDS

STAMPS = [f"2016-07-11T{h:02d}:00:00-05:00" for h in range(24)]
HOSTILE = [*HTML_NAMES.values(), *UNSAFE_BUILDING_IDS.values(), "a & b", "&lt;b&gt;"]


def _strings(node: Any) -> Iterator[str]:
    if isinstance(node, str):
        yield node
    elif isinstance(node, dict):
        for value in node.values():
            yield from _strings(value)
    elif isinstance(node, list | tuple):
        for value in node:
            yield from _strings(value)


def _assert_no_markup(fig: dict[str, Any]) -> None:
    for text in _strings(fig):
        bare = text.replace("<extra>", "").replace("</extra>", "")  # our hover template tag
        assert "<" not in bare and ">" not in bare, text


@pytest.mark.parametrize("text", HOSTILE)
def test_plain_text_is_shown_by_plotly_as_the_original_string(text: str) -> None:
    escaped = plain_text(text)
    assert "<" not in escaped and ">" not in escaped
    assert html.unescape(escaped) == text  # Plotly.js turns &lt; &gt; &amp; back


@pytest.mark.parametrize("n_buildings", [len(HOSTILE), 40], ids=["all-lines", "samples"])
def test_building_ids_in_temperature_legends_and_hovers_are_plain_text(n_buildings: int
                                                                       ) -> None:
    ids = [HOSTILE[j % len(HOSTILE)] + ("" if j < len(HOSTILE) else f"#{j}")
           for j in range(n_buildings)]
    temps = 22.5 + np.random.default_rng(0).uniform(0, 1, (24, n_buildings))
    fig = temperature_figure(STAMPS, temps, ids, np.full(n_buildings, 22.5),
                             np.full(n_buildings, 23.5))
    _assert_no_markup(fig)
    lines = [t for t in fig["data"] if "comfort" not in t["name"] and "%" not in t["name"]
             and t["name"] != "median"]
    assert lines, [t["name"] for t in fig["data"]]
    for trace in lines:
        shown = html.unescape(trace["name"]).removeprefix("building ")
        assert shown in ids
        assert html.unescape(trace["hovertemplate"]).endswith(f"<extra>{shown}</extra>")


@pytest.mark.parametrize("name", HOSTILE)
def test_a_profile_name_in_the_figure_title_is_plain_text(name: str) -> None:
    fig = profile_figure(STAMPS, np.linspace(0, 10, 24), np.full(24, 25.0),
                         np.linspace(0, 900, 24), title=profile_title(name, 24, 60))
    _assert_no_markup(fig)
    assert html.unescape(fig["layout"]["title"]["text"]) == f"Profile {name}: 24 steps of 60 min"
