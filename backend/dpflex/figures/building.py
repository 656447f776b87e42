"""One building of a run: indoor temperature against its comfort band, and its HVAC
on/off, over time."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from .style import (
    COLORS,
    TITLE_LINE_PX,
    band_traces,
    hang_title,
    plain_text,
    style,
    time_axis,
    to_json,
    values,
)


def building_trace_figure(
    timestamps: Sequence[str],
    building_id: str,
    temp_indoor_c: npt.ArrayLike,
    hvac_on: npt.ArrayLike,
    temp_min_c: float | None,
    temp_max_c: float | None,
) -> dict[str, Any]:
    """Top: indoor temperature [°C] at the start of each step with the band shaded;
    bottom: HVAC on (1) or off (0) held during each step."""
    temps = np.asarray(temp_indoor_c, dtype=np.float64)
    on = np.asarray(hvac_on, dtype=np.float64)
    x, x_title = time_axis(timestamps[: temps.shape[0]])
    fig = make_subplots(
        rows=2, cols=1, shared_xaxes=True, row_heights=[0.72, 0.28], vertical_spacing=0.08
    )
    # two lines: one ran off a phone (390 px) under the chart's buttons
    style(fig, f"Building {plain_text(building_id)}<br>indoor temperature and HVAC", height=440)
    hang_title(fig, 2, below_px=TITLE_LINE_PX)
    if temp_min_c is not None and temp_max_c is not None:
        for trace in band_traces(
            x,
            np.full(temps.shape[0], temp_min_c),
            np.full(temps.shape[0], temp_max_c),
            name=f"comfort band {temp_min_c:g}–{temp_max_c:g} °C",
            fillcolor=COLORS["comfort"],
            unit="°C",
            hover_label=("comfort min", "comfort max"),
            legendgroup="comfort",
        ):
            fig.add_trace(trace, row=1, col=1)
    fig.add_trace(
        go.Scatter(
            x=x,
            y=values(temps),
            name="indoor temperature",
            mode="lines",
            line={"color": COLORS["fleet"], "width": 2},
            hovertemplate="%{y:.2f} °C<extra>indoor</extra>",
        ),
        row=1,
        col=1,
    )
    fig.add_trace(
        go.Scatter(
            x=x,
            y=values(on, 0),
            name="HVAC on (1) / off (0)",
            mode="lines",
            line={"color": COLORS["reference"], "width": 1.5, "shape": "hv"},
            hovertemplate="%{y}<extra>HVAC</extra>",
        ),
        row=2,
        col=1,
    )
    fig.update_yaxes(title_text="indoor [°C]", row=1, col=1)
    fig.update_yaxes(
        title_text="HVAC",
        tickvals=[0, 1],
        ticktext=["off", "on"],
        range=[-0.15, 1.15],
        row=2,
        col=1,
    )
    fig.update_xaxes(title_text=x_title, row=2, col=1)
    return to_json(fig)
