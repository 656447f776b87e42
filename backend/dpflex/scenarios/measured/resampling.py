"""Step means of a source series on the profile's time grid (see the package doc:
"Time grid and resampling")."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

Kind = Literal["instantaneous", "interval"]


@dataclass(frozen=True)
class Series:
    """A source series on naive local-standard clock time.

    ``clock`` holds the labels as in the file; for ``kind="interval"`` the value is the mean
    over ``[clock - interval, clock)`` when ``label == "end"`` and over
    ``[clock, clock + interval)`` when ``label == "start"``.
    """

    name: str
    clock: pd.DatetimeIndex
    values: FloatArray
    kind: Kind
    interval_min: int
    label: Literal["start", "end", "instant"]
    filled: npt.NDArray[np.bool_]  # values that were missing and filled by interpolation
    padded: npt.NDArray[np.bool_] | None = None  # rows copied by the cyclic TMY wrap


def linear_step_means(xp: FloatArray, fp: FloatArray, starts: FloatArray, dt: float) -> FloatArray:
    """Exact mean over ``[s, s + dt)`` of the straight lines through ``(xp, fp)``
    (held constant outside ``[xp[0], xp[-1]]``)."""
    seg = np.diff(xp) * (fp[:-1] + fp[1:]) / 2.0
    cum = np.concatenate([[0.0], np.cumsum(seg)])

    def integral(x: FloatArray) -> FloatArray:
        i = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, len(xp) - 1)
        fx = np.interp(x, xp, fp)
        return np.asarray(cum[i] + (x - xp[i]) * (fp[i] + fx) / 2.0, dtype=np.float64)

    return (integral(starts + dt) - integral(starts)) / dt


def resample(
    series: Series, grid_start: datetime, steps: int, dt_min: int
) -> tuple[FloatArray, dict[str, object]]:
    """Step means of ``series`` over ``steps`` steps of ``dt_min`` from ``grid_start``."""
    w = series.interval_min
    minutes = np.asarray((series.clock - pd.Timestamp(grid_start)) / pd.Timedelta(minutes=1))
    starts = np.arange(steps, dtype=np.float64) * dt_min
    record: dict[str, object] = {
        "op": "resample",
        "series": series.name,
        "source_resolution_min": w,
        "source_kind": series.kind,
        "target_step_min": dt_min,
    }
    if series.kind == "interval":
        iv_start = minutes - w if series.label == "end" else minutes
        record["source_interval"] = (
            f"value = mean over [label - {w} min, label)"
            if series.label == "end"
            else f"value = mean over [label, label + {w} min)"
        )
        if dt_min >= w:
            values, used, how = _interval_block_means(series, iv_start, starts, dt_min)
        else:
            values, used, how = _interval_midpoint_lines(series, iv_start, starts, dt_min)
    else:
        values, used, how = _instantaneous_lines(series, minutes, starts, dt_min)
    record.update(how)
    record["source_points_used"] = int(used.sum())
    record["source_points_gap_filled_among_used"] = int(np.sum(series.filled & used))
    if series.padded is not None:
        record["tmy_cyclic_wrap_used"] = bool(np.any(series.padded & used))
    return np.asarray(values, dtype=np.float64), record


_Resampled = tuple[FloatArray, BoolArray, dict[str, object]]
"""Step means, which source points were used, and how (the record's method fields)."""


def _interval_block_means(
    series: Series, iv_start: FloatArray, starts: FloatArray, dt_min: int
) -> _Resampled:
    """Interval means at the step length or a multiple of it: the plain mean of the source
    intervals inside each step (``iv_start``: interval starts [min from the grid start])."""
    w = series.interval_min
    end = starts.shape[0] * dt_min
    used = (iv_start >= 0) & (iv_start < end)
    k = dt_min // w
    if dt_min % w:
        raise AssertionError("step not a multiple of the source interval")
    pos = {float(m): i for i, m in enumerate(iv_start)}
    idx = np.array([pos[float(s)] for s in starts])
    block = np.stack([series.values[idx + j] for j in range(k)], axis=1)
    if not np.all(np.diff(iv_start[idx[0] : idx[-1] + k]) == w):
        raise AssertionError("source grid is not contiguous")  # pragma: no cover
    method = (
        "identity (same resolution and grid): value passes through unchanged"
        if k == 1
        else f"downsampling: plain mean of the {k} source intervals inside each step"
    )
    return block.mean(axis=1), used, {"method": method}


def _interval_midpoint_lines(
    series: Series, iv_start: FloatArray, starts: FloatArray, dt_min: int
) -> _Resampled:
    """Interval means on a finer grid: the exact step means of the straight lines between
    the interval midpoints."""
    w = series.interval_min
    end = starts.shape[0] * dt_min
    mid = iv_start + w / 2.0
    lo = np.searchsorted(mid, -w, side="left")
    hi = np.searchsorted(mid, end + w, side="right")
    sl = slice(max(lo - 1, 0), min(hi + 1, len(mid)))
    values = linear_step_means(mid[sl], series.values[sl], starts, float(dt_min))
    used = np.zeros(len(mid), dtype=bool)
    used[sl] = True
    method = (
        f"upsampling: straight lines between interval midpoints (label "
        f"{'-' if series.label == 'end' else '+'} {w / 2:g} min), exact time-average "
        "of the line over each step"
    )
    return values, used, {"method": method, "edge_hold": bool(mid[sl][0] > 0 or mid[sl][-1] < end)}


def _instantaneous_lines(
    series: Series, minutes: FloatArray, starts: FloatArray, dt_min: int
) -> _Resampled:
    """Instantaneous samples (``minutes`` from the grid start): the exact step means of the
    straight lines through them, at any step length."""
    w = series.interval_min
    end = starts.shape[0] * dt_min
    lo = np.searchsorted(minutes, 0, side="right") - 1
    hi = np.searchsorted(minutes, end, side="left")
    sl = slice(max(lo - 1, 0), min(hi + 2, len(minutes)))
    values = linear_step_means(minutes[sl], series.values[sl], starts, float(dt_min))
    used = np.zeros(len(minutes), dtype=bool)
    used[sl] = True
    how = (
        "upsampling (linear interpolation)"
        if dt_min < w
        else ("same resolution" if dt_min == w else "downsampling (time-weighted interval mean)")
    )
    method = (
        f"{how}: straight lines through the instantaneous samples, exact time-average "
        "of the line over each step"
    )
    return (
        values,
        used,
        {"method": method, "edge_hold": bool(minutes[sl][0] > 0 or minutes[sl][-1] < end)},
    )
