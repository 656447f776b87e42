"""Figure of a PV and weather profile: PV, outdoor temperature and irradiance."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from .downsample import envelope_indices, take
from .style import COLORS, ROUND_DIGITS, plain_text, style, time_axis, to_json, values


def _line(timestamps: Sequence[str], y: npt.ArrayLike, digits: int = ROUND_DIGITS
          ) -> dict[str, Any]:
    """x (UTC) and y of one line, cut to its min/max envelope before anything else is
    built from it, so that the cost of the figure does not grow with the profile."""
    arr = np.asarray(y, dtype=np.float64)
    keep = envelope_indices(arr)
    x, _ = time_axis(take(timestamps, keep))
    return {"x": x, "y": values(arr[keep], digits)}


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
    temperature [°C] and global horizontal irradiance [W/m²]. Each line longer than a
    screen can show is its min/max envelope (:mod:`dpflex.figures.downsample`)."""
    _, x_title = time_axis(timestamps[:1])
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.07)
    style(fig, title, height=600)
    fig.add_trace(go.Scatter(
        **_line(timestamps, pv_kw), name="PV", mode="lines", line={"color": COLORS["pv"]},
        hovertemplate="%{y:.2f} kW<extra>PV</extra>"), row=1, col=1)
    if base_load_kw is not None:
        fig.add_trace(go.Scatter(
            **_line(timestamps, base_load_kw), name="base load", mode="lines",
            line={"color": COLORS["reference"], "dash": "dot"},
            hovertemplate="%{y:.2f} kW<extra>base load</extra>"), row=1, col=1)
    fig.add_trace(go.Scatter(
        **_line(timestamps, temp_outdoor_c), name="outdoor temperature", mode="lines",
        line={"color": COLORS["realised"]},
        hovertemplate="%{y:.1f} °C<extra>outdoor temperature</extra>"), row=2, col=1)
    fig.add_trace(go.Scatter(
        **_line(timestamps, ghi_w_m2, 1), name="irradiance (GHI)", mode="lines",
        line={"color": "#cc79a7", "width": 1.2}, fill="tozeroy",
        fillcolor="rgba(204, 121, 167, 0.15)",
        hovertemplate="%{y:.0f} W/m²<extra>GHI</extra>"), row=3, col=1)
    fig.update_yaxes(title_text="PV [kW]", row=1, col=1, rangemode="tozero")
    fig.update_yaxes(title_text="T outdoor [°C]", row=2, col=1)
    fig.update_yaxes(title_text="GHI [W/m²]", row=3, col=1, rangemode="tozero")
    fig.update_xaxes(title_text=x_title, row=3, col=1)
    return to_json(fig)
