"""The tracking of a running run so far: reference against fleet power up to the last
finished step, on a time axis that already spans the whole run."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dpflex.text import plural

from .run import tracking_traces
from .style import new_figure, time_axis, to_json


def live_tracking_figure(
    timestamps: Sequence[str],
    reference_kw: Sequence[float | None],
    fleet_power_kw: Sequence[float | None],
    pv_kw: Sequence[float | None],
    *,
    step: int,
    steps: int,
    run_end: str | None = None,
    status: str = "running",
) -> dict[str, object]:
    """PV, the reference and the fleet power [kW] of the ``step`` steps finished of
    ``steps``; the x axis runs to ``run_end`` (the start of the run's last step). The
    title says what it is for the run's ``status`` (:func:`live_title`)."""
    x, x_title = time_axis(timestamps)
    fig = new_figure(live_title(status, step, steps), height=360)
    for trace in tracking_traces(x, pv_kw, reference_kw, fleet_power_kw):
        fig.add_trace(trace)
    if x and run_end is not None:
        end, _ = time_axis([run_end])
        fig.update_xaxes(range=[x[0], end[0]])
    fig.update_xaxes(title_text=x_title)
    fig.update_yaxes(title_text="power [kW]")
    return to_json(fig)


def live_title(status: str, step: int, steps: int) -> str:
    """What the live chart shows for a run in ``status`` with ``step`` of ``steps`` steps
    finished: the tracking so far while it is queued or running, the tracking until it
    stopped once it was cancelled or failed (no more will come), all of it once it
    succeeded."""
    if status == "cancelled":
        return f"Tracking until it was cancelled at step {step} of {steps}"
    if status == "failed":
        return f"Tracking until it failed at step {step} of {steps}"
    if status == "succeeded":
        return f"Tracking of all {plural(steps, 'step')}"
    return f"Tracking so far: step {step} of {steps}"


def rmse_so_far_kw(
    reference_kw: Sequence[float | None], fleet_power_kw: Sequence[float | None]
) -> float | None:
    """Root mean square of fleet power - reference over the finished steps [kW]."""
    ref = np.array([np.nan if v is None else v for v in reference_kw], dtype=np.float64)
    fleet = np.array([np.nan if v is None else v for v in fleet_power_kw], dtype=np.float64)
    err = fleet - ref
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if err.size else None
