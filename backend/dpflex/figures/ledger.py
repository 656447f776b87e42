"""Figure of a profile's privacy ledger: epsilon per 24-hour window against the cap, and
one mark per release over the steps it covers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy.typing as npt
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from .style import COLORS, style, time_axis, to_json, values


@dataclass(frozen=True)
class LedgerMark:
    """One release on the ledger chart.

    Attributes
    ----------
    label : how the release is named on the chart, e.g. ``"release 3 (run 12)"``
    first_step, last_step : ISO 8601 start of the first and last step it covers
    epsilon_per_step : what each of its steps spends [-]
    epsilon_per_day : the most it spends in one 24-hour window [-]
    mechanism : ``"laplace"`` or ``"gaussian"``
    revoked : its public link was revoked (its epsilon stays spent)
    """

    label: str
    first_step: str
    last_step: str
    epsilon_per_step: float
    epsilon_per_day: float
    mechanism: str
    revoked: bool


def ledger_figure(window_starts: Sequence[str], epsilon_per_window: npt.ArrayLike,
                  epsilon_cap: float | None, marks: Sequence[LedgerMark]) -> dict[str, Any]:
    """Top: the epsilon spent in the 24-hour window starting at each step [-], with the
    cap. Bottom: one horizontal mark per release over the steps it covers."""
    x, x_title = time_axis(window_starts)
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.12,
                        row_heights=[0.66, 0.34],
                        subplot_titles=("ε spent in the 24-hour window starting here",
                                        "releases (one mark each, over the steps covered)"))
    style(fig, "Privacy budget ledger of this profile's data", height=460 + 18 * len(marks))
    fig.add_trace(go.Scatter(
        x=x, y=values(epsilon_per_window, 6), name="ε per 24-hour window", mode="lines",
        line={"color": COLORS["reference"], "width": 2, "shape": "hv"}, fill="tozeroy",
        fillcolor="rgba(0, 114, 178, 0.12)",
        hovertemplate="ε %{y:.4g} [-] in the 24 h from here<extra>spent</extra>"),
        row=1, col=1)
    if epsilon_cap is not None and x:
        fig.add_trace(go.Scatter(
            x=[x[0], x[-1]], y=[epsilon_cap, epsilon_cap], name=f"budget ε {epsilon_cap:g} "
            "per day", mode="lines", line={"color": COLORS["realised"], "width": 2,
                                           "dash": "dash"},
            hovertemplate="budget ε %{y:.4g} [-] per 24 h<extra>cap</extra>"), row=1, col=1)
    for mark in marks:
        span, _ = time_axis([mark.first_step, mark.last_step])
        state = "revoked (ε stays spent)" if mark.revoked else "public"
        fig.add_trace(go.Scatter(
            x=span, y=[mark.label, mark.label], name=mark.label, mode="lines+markers",
            showlegend=False, line={"color": COLORS["outdoor" if mark.revoked else "fleet"],
                                    "width": 8},
            marker={"size": 10, "symbol": "line-ns-open"},
            hovertemplate=(f"{mark.label}: {mark.mechanism}, ε {mark.epsilon_per_step:.4g} [-] "
                           f"per step, {mark.epsilon_per_day:.4g} [-] per day, {state}"
                           "<extra></extra>")), row=2, col=1)
    if epsilon_cap is None:
        fig.add_annotation(text="no budget set: nothing can be released until an admin sets "
                           "one", xref="x domain", yref="y domain", x=0.5, y=0.9,
                           showarrow=False, font={"color": "#5b6675"})
    fig.update_yaxes(title_text="ε per 24 h [-]", row=1, col=1, rangemode="tozero")
    fig.update_yaxes(title_text="release [-]", row=2, col=1, type="category", autorange="reversed")
    fig.update_xaxes(title_text=x_title, row=2, col=1)
    fig.update_layout(hovermode="closest")
    return to_json(fig)
