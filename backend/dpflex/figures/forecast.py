"""What the controller was told: forecast against actual PV, error by lead, value of
information (docs/forecasts.md)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dpflex.core.forecast import forecast_error_by_lead

from .style import (
    COLORS,
    SUBPLOT_TITLE_PX,
    hang_title,
    optional_values,
    plain_text,
    style,
    time_axis,
    to_json,
    values,
)


def _matrix(rows: Sequence[Sequence[Any]]) -> np.ndarray:
    return np.array([[np.nan if v is None else float(v) for v in row] for row in rows],
                    dtype=np.float64)


def forecast_figure(
    timestamps: Sequence[str], pv_kw: Sequence[Any], forecast_pv_kw: Sequence[Sequence[Any]],
    *, forecaster: str, value_of_information: Mapping[str, Any] | None = None,
    rmse_all_kw: float | None = None,
) -> dict[str, Any]:
    """Three panels: actual PV with the forecasts of lead 0 and of the horizon's last lead,
    each at its target time [kW]; MAE by lead of this forecaster and of persistence [kW];
    tracking RMSE of this run and of the same run with ``perfect`` forecasts [kW] (when
    the run measured the value of information)."""
    pv = np.array([np.nan if v is None else float(v) for v in pv_kw], dtype=np.float64)
    fc = _matrix(forecast_pv_kw)
    n_steps, horizon = fc.shape if fc.size else (len(pv), 1)
    x, x_title = time_axis(timestamps)
    last = horizon - 1
    at_target = np.full(n_steps, np.nan)  # the lead-`last` forecast placed at its target
    if n_steps > last:
        at_target[last:] = fc[: n_steps - last, last]
    persistence = np.concatenate([[np.nan], pv[:-1]])
    peak = float(np.nanmax(pv)) if np.isfinite(pv).any() else 0.0
    lead = forecast_error_by_lead(fc, pv, persistence, peak) if fc.size else []
    label = ("perfect (the paper's oracle: not achievable)" if forecaster == "perfect"
             else forecaster)
    # One figure for every screen: on a phone (390 px) each bottom panel is about 110 px
    # wide, so their titles take two short lines, and the rows stand far enough apart
    # for those two lines below the time axis's two-line ticks and its title; the title
    # names the forecaster on a line of its own.
    fig = make_subplots(rows=2, cols=2, specs=[[{"colspan": 2}, None], [{}, {}]],
                        vertical_spacing=0.25, horizontal_spacing=0.12,
                        subplot_titles=("PV: actual and forecast<br>at its target time",
                                        "PV forecast error<br>by lead",
                                        "value of<br>information"))
    style(fig, "<br>".join(["Forecasts the controller planned on:", plain_text(label)]),
          height=720)
    hang_title(fig, 2, below_px=3 * SUBPLOT_TITLE_PX)
    fig.add_trace(go.Scatter(x=x, y=values(pv), name="PV actual", mode="lines",
                             line={"color": COLORS["pv"], "width": 2},
                             hovertemplate="%{y:.2f} kW<extra>actual</extra>"), row=1, col=1)
    fig.add_trace(go.Scatter(x=x, y=values(fc[:, 0]) if fc.size else [], name="forecast, lead 0",
                             mode="lines", line={"color": COLORS["reference"], "width": 1.5,
                                                 "dash": "dot"},
                             hovertemplate="%{y:.2f} kW<extra>lead 0</extra>"), row=1, col=1)
    if last > 0:
        fig.add_trace(go.Scatter(
            x=x, y=values(at_target), name=f"forecast, lead {last} (horizon end)",
            mode="lines", line={"color": COLORS["fleet"], "width": 1.5, "dash": "dash"},
            hovertemplate=f"%{{y:.2f}} kW<extra>lead {last}</extra>"), row=1, col=1)
    leads = [e["lead_steps"] for e in lead]
    fig.add_trace(go.Bar(x=leads, y=optional_values([e["mae_kw"] for e in lead], 4),
                         name=f"MAE {forecaster}", marker={"color": COLORS["reference"]},
                         customdata=optional_values([e["skill"] for e in lead], 3),
                         hovertemplate="lead %{x}: %{y:.2f} kW (skill %{customdata})"
                                       "<extra></extra>"), row=2, col=1)
    fig.add_trace(go.Bar(x=leads, y=optional_values([e["mae_persistence_kw"] for e in lead], 4),
                         name="MAE persistence", marker={"color": COLORS["pv"]},
                         hovertemplate="lead %{x}: %{y:.2f} kW<extra>persistence</extra>"),
                  row=2, col=1)
    if value_of_information and rmse_all_kw is not None:
        perfect = value_of_information.get("perfect_rmse_all_kw")
        fig.add_trace(go.Bar(x=[forecaster, "perfect"],
                             y=optional_values([rmse_all_kw, perfect], 3),
                             name="tracking RMSE, all steps", marker={"color": COLORS["fleet"]},
                             hovertemplate="%{x}: %{y:.2f} kW<extra>RMSE</extra>"),
                      row=2, col=2)
    else:
        # in paper coordinates at the middle of the empty panel: Plotly draws no axes for a
        # panel without traces, and a "x3 domain" note then lands on the time axis at
        # x = 0.5 ms, stretching it back to 1959
        x3, y3 = fig.layout.xaxis3.domain, fig.layout.yaxis3.domain
        fig.add_annotation(text="not measured:<br>start the run<br>with the value<br>"
                                "of information on",
                           xref="paper", yref="paper", x=(x3[0] + x3[1]) / 2,
                           y=(y3[0] + y3[1]) / 2, xanchor="center", showarrow=False,
                           font={"color": "#5b6675"})  # "auto" anchors x > 2/3 at its right
    fig.update_xaxes(title_text=x_title, row=1, col=1)
    fig.update_yaxes(title_text="PV [kW]", row=1, col=1, rangemode="tozero")
    fig.update_xaxes(title_text="lead [steps]", row=2, col=1, dtick=1)
    fig.update_yaxes(title_text="MAE [kW]", row=2, col=1, rangemode="tozero")
    fig.update_yaxes(title_text="tracking RMSE [kW]", row=2, col=2, rangemode="tozero")
    fig.update_layout(barmode="group")
    return to_json(fig)
