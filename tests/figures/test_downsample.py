"""Figures whose size does not grow with the data: min/max envelope per bucket."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dpflex.figures import profile_figure, tracking_figure
from dpflex.figures.downsample import (
    MAX_POINTS_PER_TRACE,
    bucket_size,
    downsample_figure,
    envelope_indices,
)


def test_each_bucket_keeps_its_min_and_max_and_the_ends_by_hand() -> None:
    # 3 buckets of 3 points: [5, 1, 9] [2, 2, 7] [0, 8, 3]
    y = np.array([5.0, 1.0, 9.0, 2.0, 2.0, 7.0, 0.0, 8.0, 3.0])
    assert bucket_size(9, 3) == 3
    # min and max per bucket: (1, 2), (3, 5), (6, 7); ends 0 and 8
    assert envelope_indices(y, buckets=3).tolist() == [0, 1, 2, 3, 5, 6, 7, 8]
    # a short series is kept whole
    assert envelope_indices(y, buckets=5).tolist() == list(range(9))


def test_a_gap_still_breaks_the_line_and_the_padding_is_no_gap() -> None:
    y = np.array([1.0, np.nan, 3.0, 4.0, 0.5, 6.0, 7.0])  # buckets of 3: [1 nan 3] [4 .5 6] [7]
    assert envelope_indices(y, buckets=3).tolist() == [0, 1, 2, 4, 5, 6]
    y = np.array([np.nan] * 7)
    assert envelope_indices(y, buckets=3).tolist() == [0, 3, 6]


@settings(max_examples=200, deadline=None)
@given(
    arrays(np.float64, st.integers(1, 400), elements=st.floats(-1e6, 1e6) | st.just(math.nan)),
    st.integers(1, 40),
)
def test_the_downsampled_series_keeps_every_buckets_min_and_max(y, buckets) -> None:
    keep = envelope_indices(y, buckets=buckets)
    assert keep[0] == 0 and keep[-1] == len(y) - 1
    assert np.all(np.diff(keep) > 0)
    if len(y) <= 2 * buckets:
        assert keep.tolist() == list(range(len(y)))
    else:
        assert len(keep) <= 3 * buckets + 2
    size = bucket_size(len(y), buckets) if len(y) > 2 * buckets else 1
    for start in range(0, len(y), size):
        full = y[start : start + size]
        kept = y[keep[(keep >= start) & (keep < start + size)]]
        finite = full[np.isfinite(full)]
        if finite.size:
            assert np.nanmin(kept) == finite.min() and np.nanmax(kept) == finite.max()
        assert (~np.isfinite(kept)).any() == (~np.isfinite(full)).any()


def _stamps(n: int) -> list[str]:
    t0 = datetime(2024, 7, 1, tzinfo=UTC)
    return [(t0 + timedelta(minutes=k)).isoformat() for k in range(n)]


@pytest.mark.parametrize("n_steps", [5_000, 50_000])
def test_a_profile_figure_is_bounded_whatever_the_length_of_the_profile(n_steps) -> None:
    rng = np.random.default_rng(1)
    pv = rng.uniform(0, 50, n_steps)
    pv[n_steps // 3] = 99.0  # one spike must survive
    fig = profile_figure(
        _stamps(n_steps),
        pv,
        rng.uniform(10, 30, n_steps),
        rng.uniform(0, 1000, n_steps),
        rng.uniform(0, 5, n_steps),
    )
    for trace in fig["data"]:
        assert len(trace["x"]) == len(trace["y"]) <= MAX_POINTS_PER_TRACE
    pv_trace = fig["data"][0]
    assert max(pv_trace["y"]) == 99.0 and min(pv_trace["y"]) == round(pv.min(), 4)
    assert pv_trace["x"][0] == "2024-07-01 00:00:00"
    assert pv_trace["y"][-1] == round(pv[-1], 4)
    # the same bound on the size for 10 x the steps: it does not grow with the data
    assert len(json.dumps(fig)) < 600_000


def test_a_band_keeps_both_edges_on_shared_x_values() -> None:
    n = 30_000
    rng = np.random.default_rng(2)
    lo = rng.uniform(0, 10, n)
    hi = lo + rng.uniform(0, 10, n)
    ts = {
        "envelope_min_kw": lo.tolist(),
        "envelope_max_kw": hi.tolist(),
        "pv_kw": rng.uniform(0, 5, n).tolist(),
        "reference_kw": rng.uniform(0, 5, n).tolist(),
        "fleet_power_kw": rng.uniform(0, 5, n).tolist(),
    }
    fig = tracking_figure(_stamps(n), ts)
    low, high = fig["data"][0], fig["data"][1]
    assert high["fill"] == "tonexty"
    assert low["x"] == high["x"] and len(low["x"]) <= 2 * MAX_POINTS_PER_TRACE
    assert min(low["y"]) == round(lo.min(), 4) and max(high["y"]) == round(hi.max(), 4)
    assert all(len(t["y"]) <= 2 * MAX_POINTS_PER_TRACE for t in fig["data"])


def test_customdata_follows_the_kept_points_and_other_traces_are_left_alone() -> None:
    n = 10_000
    y = [float(k % 97) for k in range(n)]
    fig = {
        "data": [
            {
                "type": "scatter",
                "x": list(range(n)),
                "y": y,
                "customdata": [f"step {k}" for k in range(n)],
            },
            {"type": "bar", "x": list(range(n)), "y": y},
        ]
    }
    downsample_figure(fig)
    line = fig["data"][0]
    assert all(c == f"step {x}" for x, c in zip(line["x"], line["customdata"], strict=True))
    assert len(fig["data"][1]["y"]) == n
