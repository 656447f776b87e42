"""Figure of a public release: the released reference over time, and nothing else.

Built only from what is released (timestamps and ``reference_kw``) and public settings
(mechanism, epsilon), so it is covered by the guarantee like the reference itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy.typing as npt
import plotly.graph_objects as go

from .style import COLORS, new_figure, time_axis, to_json, values


def public_reference_figure(timestamps: Sequence[str], reference_kw: npt.ArrayLike, *,
                            mechanism: str, epsilon_per_step: float) -> dict[str, Any]:
    """The released reference P_NetPV [kW] against time, titled with its mechanism and
    epsilon per step."""
    x, x_title = time_axis(timestamps)
    label = "Laplace" if mechanism == "laplace" else "Gaussian"
    fig = new_figure(f"Released reference P_NetPV ({label} mechanism, ε = "
                     f"{epsilon_per_step:.4g} per step)", height=420)
    fig.add_trace(go.Scatter(
        x=x, y=values(reference_kw), name="released reference P_NetPV", mode="lines",
        line={"color": COLORS["reference"], "width": 1.6, "shape": "hv"},
        hovertemplate="%{y:.2f} kW<extra>reference</extra>"))
    fig.update_xaxes(title_text=x_title)
    fig.update_yaxes(title_text="reference [kW]")
    fig.update_layout(showlegend=False)
    return to_json(fig)
