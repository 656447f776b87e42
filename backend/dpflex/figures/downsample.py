"""Downsample long series to what a screen can show: a min/max envelope per pixel bucket.

A chart is at most a few thousand pixels wide. A series longer than
:data:`MAX_POINTS_PER_TRACE` is cut into at most :data:`BUCKETS` runs of consecutive
points (buckets) and each bucket keeps only its lowest and highest point (plus its first
missing value, so that a gap still breaks the line); the first and the last point are
always kept. Drawn as a line, the result covers exactly the same vertical range in every
bucket as the full series, so no peak or dip disappears, and a figure's size no longer
grows with the data. The CSV exports are not touched: they stay at full resolution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

BUCKETS = 1000
"""Buckets (about one per pixel of a wide chart) a long series is cut into."""

MAX_POINTS_PER_TRACE = 2 * BUCKETS + 2
"""Series up to this long are drawn as they are; longer ones are downsampled."""

IntArray = npt.NDArray[np.intp]


def bucket_size(n_points: int, buckets: int = BUCKETS) -> int:
    """Points per bucket when ``n_points`` are cut into at most ``buckets`` buckets of
    equal size (the last one may be shorter)."""
    return max(1, math.ceil(n_points / max(1, buckets)))


def envelope_indices(y: npt.ArrayLike, buckets: int = BUCKETS) -> IntArray:
    """Sorted indices of the points of ``y`` that draw its min/max envelope.

    Per bucket of :func:`bucket_size` consecutive points: the index of its smallest and
    of its largest finite value, and of its first missing (nan/inf) value if it has one;
    plus the first and the last index. At most ``3 * buckets + 2`` indices (``2 *
    buckets + 2`` without missing values); every index when ``y`` has no more points
    than twice the number of buckets.
    """
    arr = np.asarray(y, dtype=np.float64).ravel()
    n = arr.size
    if n <= 2 * buckets:
        return np.arange(n, dtype=np.intp)
    size = bucket_size(n, buckets)
    n_buckets = math.ceil(n / size)
    padded = np.full(n_buckets * size, np.nan)
    padded[:n] = arr
    grid = padded.reshape(n_buckets, size)
    finite = np.isfinite(grid)
    starts = np.arange(n_buckets, dtype=np.intp) * size
    low = np.argmin(np.where(finite, grid, np.inf), axis=1) + starts
    high = np.argmax(np.where(finite, grid, -np.inf), axis=1) + starts
    has_value = finite.any(axis=1)
    missing = ~finite
    missing[-1, n - starts[-1] :] = False  # the padding is not a gap
    has_gap = missing.any(axis=1)
    gap = np.argmax(missing, axis=1) + starts
    picked = np.concatenate(
        [
            low[has_value],
            high[has_value],
            gap[has_gap],
            np.array([0, n - 1], dtype=np.intp),
        ]
    )
    return np.unique(picked)


def union_indices(*series: npt.ArrayLike, buckets: int = BUCKETS) -> IntArray:
    """Indices that keep the envelope of every one of ``series`` (all the same length):
    for bands drawn as two traces that must share their x values."""
    parts = [envelope_indices(s, buckets) for s in series]
    return np.unique(np.concatenate(parts)) if parts else np.arange(0, dtype=np.intp)


def take(items: Sequence[Any] | npt.NDArray[Any], indices: IntArray) -> list[Any]:
    """``items`` at ``indices`` as a list."""
    if isinstance(items, np.ndarray):
        out: list[Any] = items[indices].tolist()
        return out
    return [items[int(i)] for i in indices]


_PER_POINT = ("x", "y", "customdata", "text", "hovertext")


def _numbers(values: Sequence[Any]) -> npt.NDArray[np.float64]:
    return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)


def _long(trace: dict[str, Any], limit: int) -> bool:
    if trace.get("type", "scatter") not in ("scatter", "scattergl"):
        return False
    x, y = trace.get("x"), trace.get("y")
    return (
        isinstance(x, list | tuple)
        and isinstance(y, list | tuple)
        and len(x) == len(y)
        and len(y) > limit
    )


def _apply(trace: dict[str, Any], indices: IntArray) -> None:
    n = len(trace["y"])
    for key in _PER_POINT:
        value = trace.get(key)
        if isinstance(value, list | tuple) and len(value) == n:
            trace[key] = take(value, indices)


def downsample_figure(
    figure: dict[str, Any], *, buckets: int = BUCKETS, limit: int = MAX_POINTS_PER_TRACE
) -> dict[str, Any]:
    """Downsample, in place, every line trace of ``figure`` (a Plotly figure dict) longer
    than ``limit`` points to its min/max envelope (:func:`envelope_indices`). A trace
    that fills to the one before it (``fill="tonexty"``, a band's upper edge) and that
    one share the union of their indices, so the band keeps both edges exactly."""
    traces: list[dict[str, Any]] = figure.get("data", [])
    done: set[int] = set()
    for i, trace in enumerate(traces):
        if i in done or not _long(trace, limit):
            continue
        pair = (
            i + 1 < len(traces)
            and traces[i + 1].get("fill") == "tonexty"
            and _long(traces[i + 1], limit)
            and len(traces[i + 1]["y"]) == len(trace["y"])
        )
        members = [i, i + 1] if pair else [i]
        indices = union_indices(*(_numbers(traces[j]["y"]) for j in members), buckets=buckets)
        for j in members:
            _apply(traces[j], indices)
            done.add(j)
    return figure
