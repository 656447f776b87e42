"""Figure comparing runs: tracking RMSE and noise scale against epsilon (a sweep), one
trace per controller (and forecaster), so that runs of different controllers are never
joined into one line."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dpflex.text import plural

from .style import COLORS, hang_title, optional_values, plain_text, style, to_json

GROUP_COLORS = (COLORS["reference"], COLORS["pv"], COLORS["fleet"], COLORS["realised"],
                "#cc79a7", COLORS["noise"])
"""One colour per controller (and forecaster) trace group."""


@dataclass(frozen=True)
class CompareRow:
    """One run of a comparison.

    Attributes
    ----------
    run_id : the run's id
    epsilon : per-step epsilon [-]
    scale_kw : noise scale, Laplace b or Gaussian sigma [kW]
    rmse_all_kw : tracking RMSE over all steps [kW]
    rmse_inside_envelope_kw : tracking RMSE over the steps whose reference lies inside
        the flexibility envelope [kW]; None when there is none
    mechanism : ``"laplace"`` or ``"gaussian"``
    controller : the run's controller (``"miqp"``, ``"greedy"``)
    forecaster : the run's forecaster when it has one (control setting ``forecast``)
    """

    run_id: int
    epsilon: float
    scale_kw: float
    rmse_all_kw: float | None
    rmse_inside_envelope_kw: float | None
    mechanism: str
    controller: str = ""
    forecaster: str | None = None

    @property
    def group(self) -> str:
        """The trace this run belongs to: its controller, and forecaster when present."""
        name = self.controller or "controller?"
        return f"{name} + {self.forecaster}" if self.forecaster else name


MAX_EPSILON_TICKS = 8
"""Up to this many distinct epsilons each gets its own labelled tick."""


def epsilon_ticks(epsilons: Sequence[float]) -> dict[str, Any]:
    """Log-axis ticks at the runs' own epsilons, written plainly (0.05, 0.1, 1), instead of
    Plotly's minor-digit labels ("5 6 7 8 9 0.1 2 3")."""
    values = sorted(set(epsilons))
    if len(values) > MAX_EPSILON_TICKS:  # too many to label each: 1-2-5 in every decade
        low, high = math.floor(math.log10(values[0])), math.ceil(math.log10(values[-1]))
        values = [m * 10.0**d for d in range(low, high + 1) for m in (1, 2, 5)
                  if values[0] <= m * 10.0**d <= values[-1]] or values[:1]
    return {"tickmode": "array", "tickvals": values, "ticktext": [f"{v:g}" for v in values]}


def compare_figure(rows: Sequence[CompareRow], *, shared_steps: int | None = None,
                   all_steps_shared: bool = True) -> dict[str, Any]:
    """Left: tracking RMSE (all steps, inside the envelope) [kW] against epsilon. Right:
    noise scale [kW] against epsilon. Both epsilon axes are logarithmic; points are the
    runs, sorted by epsilon, with their id in the hover.

    ``shared_steps``: the RMSEs are over the steps all runs share (the title says how
    many, and that the rest was left out when ``all_steps_shared`` is False)."""
    ordered = sorted(rows, key=lambda r: (r.epsilon, r.run_id))
    groups = sorted({r.group for r in ordered})
    # one panel above the other: side by side, their axis titles ran into each other on
    # a phone
    fig = make_subplots(rows=2, cols=1, vertical_spacing=0.27,
                        subplot_titles=("tracking RMSE vs epsilon", "noise scale vs epsilon"))
    title = f"Comparison of {plural(len(ordered), 'run')}"
    if shared_steps is not None:
        title += (f"<br>RMSE over the {plural(shared_steps, 'step')} all of them share"
                  + ("" if all_steps_shared else " (their other steps left out)"))
    style(fig, title, height=720)
    if shared_steps is not None:
        hang_title(fig, 2)
    for i, group in enumerate(groups):
        mine = [r for r in ordered if r.group == group]
        eps = [r.epsilon for r in mine]
        ids = [f"run {r.run_id} ({r.mechanism}, {plain_text(group)})" for r in mine]
        color = GROUP_COLORS[i % len(GROUP_COLORS)]
        label = plain_text(group)
        fig.add_trace(go.Scatter(
            x=eps, y=optional_values(r.rmse_all_kw for r in mine), customdata=ids,
            name=f"RMSE, all steps · {label}", mode="lines+markers", legendgroup=label,
            line={"color": color},
            hovertemplate="ε %{x:g}: %{y:.2f} kW (%{customdata})<extra>RMSE all</extra>"),
            row=1, col=1)
        fig.add_trace(go.Scatter(
            x=eps, y=optional_values(r.rmse_inside_envelope_kw for r in mine), customdata=ids,
            name=f"RMSE, reference inside envelope · {label}", mode="lines+markers",
            legendgroup=label, line={"color": color, "dash": "dash"},
            hovertemplate="ε %{x:g}: %{y:.2f} kW (%{customdata})<extra>RMSE inside</extra>"),
            row=1, col=1)
        fig.add_trace(go.Scatter(
            x=eps, y=optional_values(r.scale_kw for r in mine), customdata=ids,
            name=f"noise scale (b or σ) · {label}", mode="lines+markers", legendgroup=label,
            line={"color": color, "dash": "dot"},
            hovertemplate="ε %{x:g}: %{y:.2f} kW (%{customdata})<extra>noise scale</extra>"),
            row=2, col=1)
    ticks = epsilon_ticks([r.epsilon for r in ordered])
    for row in (1, 2):
        fig.update_xaxes(title_text="epsilon per step [-] (log scale)", type="log",
                         row=row, col=1, **ticks)
    fig.update_yaxes(title_text="tracking RMSE [kW]", rangemode="tozero", row=1, col=1)
    fig.update_yaxes(title_text="noise scale [kW]", rangemode="tozero", row=2, col=1)
    fig.update_layout(hovermode="closest")
    return to_json(fig)
