"""Figure of a PV and weather profile: PV, outdoor temperature and irradiance."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy.typing as npt
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from .style import COLORS, plain_text, style, time_axis, to_json, values


def profile_title(name: str, steps: int, t_step_min: float) -> str:
    """The title of a stored profile's figure (its name shown as plain text)."""
    return f"Profile {plain_text(name)}: {steps} steps of {t_step_min:g} min"


def profile_figure(
    timestamps: Sequence[str],
    pv_kw: npt.ArrayLike,
    temp_outdoor_c: npt.ArrayLike,
    ghi_w_m2: npt.ArrayLike,
    base_load_kw: npt.ArrayLike | None = None,
    *,
    title: str = "Profile",
) -> dict[str, Any]:
    """Three stacked panels sharing the time axis: PV (and base load) [kW], outdoor
    temperature [°C] and global horizontal irradiance [W/m²]."""
    x, x_title = time_axis(timestamps)
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.07)
    style(fig, title, height=600)
    fig.add_trace(go.Scatter(
        x=x, y=values(pv_kw), name="PV", mode="lines", line={"color": COLORS["pv"]},
        hovertemplate="%{y:.2f} kW<extra>PV</extra>"), row=1, col=1)
    if base_load_kw is not None:
        fig.add_trace(go.Scatter(
            x=x, y=values(base_load_kw), name="base load", mode="lines",
            line={"color": COLORS["reference"], "dash": "dot"},
            hovertemplate="%{y:.2f} kW<extra>base load</extra>"), row=1, col=1)
    fig.add_trace(go.Scatter(
        x=x, y=values(temp_outdoor_c), name="outdoor temperature", mode="lines",
        line={"color": COLORS["realised"]},
        hovertemplate="%{y:.1f} °C<extra>outdoor temperature</extra>"), row=2, col=1)
    fig.add_trace(go.Scatter(
        x=x, y=values(ghi_w_m2, 1), name="irradiance (GHI)", mode="lines",
        line={"color": "#cc79a7", "width": 1.2}, fill="tozeroy",
        fillcolor="rgba(204, 121, 167, 0.15)",
        hovertemplate="%{y:.0f} W/m²<extra>GHI</extra>"), row=3, col=1)
    fig.update_yaxes(title_text="PV [kW]", row=1, col=1, rangemode="tozero")
    fig.update_yaxes(title_text="T outdoor [°C]", row=2, col=1)
    fig.update_yaxes(title_text="GHI [W/m²]", row=3, col=1, rangemode="tozero")
    fig.update_xaxes(title_text=x_title, row=3, col=1)
    return to_json(fig)
