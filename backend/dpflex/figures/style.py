"""Shared look of every dashboard figure: one small template, colours, time axes.

Each figure is a plain ``dict`` (``fig.to_plotly_json()``) that the page hands to
``Plotly.react``; every axis title carries its unit and every trace a hover template
with the unit.

Plotly.js renders trace names, titles, annotations and hover text as a small HTML
dialect (``<a href>``, ``<b>``, ``<br>`` ...): every string that comes from a user
(a profile's name, a building id) goes into a figure through :func:`plain_text`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
import numpy.typing as npt
import plotly.graph_objects as go

from .downsample import downsample_figure

COLORS = {
    "pv": "#e69f00",
    "reference": "#0072b2",
    "fleet": "#009e73",
    "envelope": "rgba(0, 114, 178, 0.13)",
    "comfort": "rgba(0, 158, 115, 0.14)",
    "band_outer": "rgba(204, 121, 167, 0.18)",
    "band_inner": "rgba(204, 121, 167, 0.38)",
    "median": "#8e3b6d",
    "noise": "#56b4e9",
    "realised": "#d55e00",
    "density": "#222222",
    "time": "#0072b2",
    "gap": "#d55e00",
    "outdoor": "#999999",
}
"""Colour-blind safe (Okabe-Ito) colours of the quantities."""

SAMPLE_COLORS = ("#332288", "#117733", "#88ccee", "#ddcc77", "#aa4499", "#44aa99")

TEMPLATE = go.layout.Template(layout={
    "font": {"family": "system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif",
             "size": 13, "color": "#1d2733"},
    "paper_bgcolor": "white",
    "plot_bgcolor": "white",
    "colorway": ["#0072b2", "#e69f00", "#009e73", "#d55e00", "#cc79a7", "#56b4e9"],
    "hovermode": "x unified",
    "hoverlabel": {"namelength": -1},
    "margin": {"l": 70, "r": 24, "t": 56, "b": 96},
    "legend": {"orientation": "h", "x": 0, "xanchor": "left", "y": 0, "yanchor": "bottom",
               "yref": "container"},
    "xaxis": {"showgrid": True, "gridcolor": "#e6e9ee", "linecolor": "#9aa4b1",
              "ticks": "outside", "zeroline": False, "automargin": True},
    "yaxis": {"showgrid": True, "gridcolor": "#e6e9ee", "linecolor": "#9aa4b1",
              "ticks": "outside", "zeroline": False, "automargin": True},
})

ROUND_DIGITS = 4
"""Values sent to the page are rounded to this many decimals (0.1 W, 0.0001 °C): far
below what a chart can show, and it keeps the JSON of a long run small."""


def plain_text(text: object) -> str:
    """``text`` as a string that Plotly shows literally: ``&``, ``<`` and ``>`` become
    the entities Plotly.js turns back into those characters, so no tag is ever made."""
    return str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def values(array: npt.ArrayLike, digits: int = ROUND_DIGITS) -> list[float | None]:
    """A JSON-ready list: rounded floats, None for missing (nan/inf) values."""
    arr = np.asarray(array, dtype=np.float64).ravel()
    out: list[float | None] = []
    for v in np.round(arr, digits).tolist():
        out.append(v if math.isfinite(v) else None)
    return out


def optional_values(items: Iterable[float | None], digits: int = ROUND_DIGITS
                    ) -> list[float | None]:
    """Like :func:`values` for a list that may already hold None."""
    return values([math.nan if v is None else float(v) for v in items], digits)


TIME_TITLE = "time (UTC)"
"""The one rule for times on the dashboard: every time is shown in UTC and says so
(chart axes, tables, "created" stamps)."""


def time_axis(timestamps: Sequence[str]) -> tuple[list[str], str]:
    """Plotly date strings in UTC and the axis title :data:`TIME_TITLE`.

    Plotly.js has no time zones: each ISO 8601 timestamp is converted to UTC (one
    without an offset is taken as UTC) and written without an offset.
    """
    x = []
    for t in timestamps:
        parsed = datetime.fromisoformat(t)
        if parsed.tzinfo is not None:
            parsed = parsed.astimezone(UTC)
        x.append(parsed.replace(tzinfo=None).isoformat(sep=" "))
    return x, TIME_TITLE


def new_figure(title: str, *, height: int = 380) -> go.Figure:
    fig = go.Figure()
    style(fig, title, height=height)
    return fig


def style(fig: go.Figure, title: str, *, height: int = 380) -> go.Figure:
    fig.update_layout(template=TEMPLATE, height=height,
                      title={"text": title, "x": 0, "xanchor": "left", "font": {"size": 15}})
    return fig


TITLE_LINE_PX = 20
"""Height of one line of a figure title (15 px font) [px]."""
SUBPLOT_TITLE_PX = 24
"""Height of one line of a subplot's title (16 px font) above its panel [px]."""


def hang_title(fig: go.Figure, lines: int, *, below_px: int = 2 * SUBPLOT_TITLE_PX) -> None:
    """Hang a title of ``lines`` lines from the top of ``fig`` with a top margin that holds
    it and ``below_px`` under it (the first panel's title). Plotly anchors a title of
    several lines by its first line, about 14 px too high (it was cut at the top with a
    10 px pad): a pad of one line keeps it inside."""
    fig.update_layout(margin={"t": TITLE_LINE_PX * lines + below_px},
                      title={"y": 1, "yref": "container", "yanchor": "top",
                             "pad": {"t": TITLE_LINE_PX}})


def to_json(fig: go.Figure) -> dict[str, Any]:
    """The figure as the plain dict that ``Plotly.react(el, fig.data, fig.layout)`` takes,
    every line longer than a screen can show cut to its min/max envelope
    (:func:`dpflex.figures.downsample.downsample_figure`)."""
    out: dict[str, Any] = fig.to_plotly_json()
    out.setdefault("layout", {})
    return downsample_figure(out)


def band_traces(  # noqa: PLR0913  the band's data and its plotly styling keywords, each with a default
    x: list[str],
    lower: npt.ArrayLike,
    upper: npt.ArrayLike,
    *,
    name: str,
    fillcolor: str,
    unit: str,
    hover_label: tuple[str, str],
    legendgroup: str,
    line_width: float = 0.0,
    line_color: str | None = None,
    line_shape: str = "linear",
    xaxis: str | None = None,
    yaxis: str | None = None,
) -> list[go.Scatter]:
    """A shaded band between ``lower`` and ``upper`` as two traces (lower first; the upper
    one fills down to it), both with hover values in ``unit``. A ``line_width`` above 0
    draws the edges too, so that a band of zero width still shows as a line."""
    common: dict[str, Any] = {"x": x, "mode": "lines",
                              "line": {"width": line_width, "color": line_color,
                                       "shape": line_shape},
                              "legendgroup": legendgroup}
    if xaxis:
        common["xaxis"] = xaxis
    if yaxis:
        common["yaxis"] = yaxis
    low = go.Scatter(y=values(lower), name=f"{name} (lower)", showlegend=False,
                     hovertemplate=f"%{{y:.2f}} {unit}<extra>{hover_label[0]}</extra>", **common)
    high = go.Scatter(y=values(upper), name=name, fill="tonexty", fillcolor=fillcolor,
                      hovertemplate=f"%{{y:.2f}} {unit}<extra>{hover_label[1]}</extra>",
                      **common)
    return [low, high]
