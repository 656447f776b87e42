"""Realised-noise audit figure (private, for the operator): the sampled noise against
what the grid sees, and the departure between them."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dpflex.core.realised_noise import SCOPE_SENTENCE, RealisedNoiseAudit

from .style import COLORS, style, time_axis, to_json, values


def realised_noise_figure(timestamps: Sequence[str], audit: RealisedNoiseAudit
                          ) -> dict[str, Any]:
    """Top: sampled noise pv_kw − reference_kw and realised noise pv_kw − fleet_power_kw
    [kW]. Bottom: their difference reference_kw − fleet_power_kw [kW]. The scope sentence
    sits under the title."""
    x, x_title = time_axis(timestamps)
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.12,
                        row_heights=[0.6, 0.4],
                        subplot_titles=("sampled and realised noise",
                                        f"departure (rms {audit.rms_departure_kw:.3g} kW)"))
    style(fig, "Realised-noise audit (private: for the operator only)", height=540)
    # the scope sentence (two lines) sits above the first panel's title, never on it: the
    # top margin holds the figure title, the sentence and the panel title in that order
    fig.update_layout(margin={"t": 140})
    fig.add_trace(go.Scatter(
        x=x, y=values(audit.sampled_noise_kw), name="sampled noise P_PV − reference",
        mode="lines", line={"color": COLORS["noise"], "width": 1.5},
        hovertemplate="%{y:.2f} kW<extra>sampled noise</extra>"), row=1, col=1)
    fig.add_trace(go.Scatter(
        x=x, y=values(audit.realised_noise_kw), name="realised noise P_PV − fleet power",
        mode="lines", line={"color": COLORS["realised"], "width": 1.2, "shape": "hv"},
        hovertemplate="%{y:.2f} kW<extra>realised noise</extra>"), row=1, col=1)
    fig.add_trace(go.Scatter(
        x=x, y=values(audit.departure_kw), name="departure reference − fleet power",
        mode="lines", line={"color": COLORS["median"], "width": 1.2, "shape": "hv"},
        hovertemplate="%{y:.2f} kW<extra>departure</extra>"), row=2, col=1)
    fig.add_annotation(text=SCOPE_SENTENCE.replace(": ", ":<br>", 1), xref="paper",
                       yref="paper", x=0, y=1.0, yshift=28, xanchor="left", yanchor="bottom",
                       showarrow=False,
                       font={"size": 11, "color": "#5b6675"})
    fig.update_yaxes(title_text="noise [kW]", row=1, col=1)
    fig.update_yaxes(title_text="departure [kW]", row=2, col=1)
    fig.update_xaxes(title_text=x_title, row=2, col=1)
    return to_json(fig)
