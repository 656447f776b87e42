"""The tracking of a running run so far: reference against fleet power up to the last
finished step, on a time axis that already spans the whole run."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import plotly.graph_objects as go

from .style import COLORS, new_figure, optional_values, time_axis, to_json


def live_tracking_figure(
    timestamps: Sequence[str],
    reference_kw: Sequence[float | None],
    fleet_power_kw: Sequence[float | None],
    pv_kw: Sequence[float | None],
    *,
    step: int,
    steps: int,
    run_end: str | None = None,
) -> dict[str, object]:
    """PV, the reference and the fleet power [kW] of the ``step`` steps finished of
    ``steps``; the x axis runs to ``run_end`` (the start of the run's last step)."""
    x, x_title = time_axis(timestamps)
    fig = new_figure(f"Tracking so far: step {step} of {steps}", height=360)
    fig.add_trace(
        go.Scatter(
            x=x,
            y=optional_values(pv_kw),
            name="PV P_PV",
            mode="lines",
            line={"color": COLORS["pv"], "width": 2},
            hovertemplate="%{y:.2f} kW<extra>PV</extra>",
        )
    )
    fig.add_trace(
        go.Scatter(
            x=x,
            y=optional_values(reference_kw),
            name="reference P_NetPV = P_PV − noise",
            mode="lines",
            line={"color": COLORS["reference"], "width": 1.5, "dash": "dot"},
            hovertemplate="%{y:.2f} kW<extra>reference</extra>",
        )
    )
    fig.add_trace(
        go.Scatter(
            x=x,
            y=optional_values(fleet_power_kw),
            name="fleet power",
            mode="lines",
            line={"color": COLORS["fleet"], "width": 2, "shape": "hv"},
            hovertemplate="%{y:.2f} kW<extra>fleet power</extra>",
        )
    )
    if x and run_end is not None:
        end, _ = time_axis([run_end])
        fig.update_xaxes(range=[x[0], end[0]])
    fig.update_xaxes(title_text=x_title)
    fig.update_yaxes(title_text="power [kW]")
    return to_json(fig)


def rmse_so_far_kw(
    reference_kw: Sequence[float | None], fleet_power_kw: Sequence[float | None]
) -> float | None:
    """Root mean square of fleet power - reference over the finished steps [kW]."""
    ref = np.array([np.nan if v is None else v for v in reference_kw], dtype=np.float64)
    fleet = np.array([np.nan if v is None else v for v in fleet_power_kw], dtype=np.float64)
    err = fleet - ref
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if err.size else None
