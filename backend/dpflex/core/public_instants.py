"""Public instants: steps whose PV is 0 by the data domain, from public geometry alone.

Where a PV source declares its location, a step during which the sun stays more than
``sun_below_deg`` (default 6 degrees, civil twilight) below the horizon has no PV at any
installation: its value is 0 by definition of the data domain, for every neighbouring
data set alike. Releasing it as exactly 0, without noise, reveals nothing and spends
nothing (``docs/privacy.md``). Which steps are public is decided from the solar position
(pvlib, NREL SPA, apparent elevation with refraction) at the step instants and the
source's latitude and longitude, never from the measured data.

A step [t, t + t_step) is public only if the *whole* step is below the threshold: the
apparent elevation is evaluated at the step start, the step end and every 5 minutes in
between, and all must be below ``-sun_below_deg``. Between samples 5 minutes apart the
elevation (second derivative at most about 4 degrees per hour squared) can exceed the
larger sampled neighbour by at most about 0.004 degrees, far inside the 6-degree margin
to the horizon, so no instant with possible PV is declared public.

pvlib is imported inside the functions (CLI start-up time).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import datetime, timedelta

import numpy as np
import numpy.typing as npt

from dpflex.core.errors import PrivacyParameterError

DEFAULT_SUN_BELOW_DEG = 6.0
"""A step is public when the sun stays more than this far below the horizon [deg]."""

SAMPLE_SPACING_H = 5.0 / 60.0
"""Most time between two elevation samples inside one step [h]."""

BoolArray = npt.NDArray[np.bool_]


def _check_location(latitude_deg: float, longitude_deg: float) -> tuple[float, float]:
    for name, value, bound in (("latitude", latitude_deg, 90.0),
                               ("longitude", longitude_deg, 180.0)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not (
                math.isfinite(value) and -bound <= value <= bound):
            raise PrivacyParameterError(
                name, f"must be a number of degrees in [-{bound:g}, {bound:g}], got {value!r}")
    return float(latitude_deg), float(longitude_deg)


def _apparent_elevation_deg(instants_ns: npt.NDArray[np.int64], latitude_deg: float,
                            longitude_deg: float) -> npt.NDArray[np.float64]:
    import pandas as pd
    from pvlib import solarposition

    times = pd.DatetimeIndex(pd.to_datetime(instants_ns, unit="ns", utc=True))
    position = solarposition.get_solarposition(times, latitude_deg, longitude_deg,
                                               method="nrel_numpy")
    return np.asarray(position["apparent_elevation"], dtype=np.float64)


def _instants_ns(step_starts_utc: Sequence[datetime]) -> npt.NDArray[np.int64]:
    out = np.empty(len(step_starts_utc), dtype=np.int64)
    for i, t in enumerate(step_starts_utc):
        if t.tzinfo is None or t.utcoffset() is None:
            raise PrivacyParameterError(
                "timestamp", f"step {i} must carry a UTC offset, got {t.isoformat()}")
        delta = t - _EPOCH_UTC  # exact: days, seconds, microseconds
        out[i] = ((delta.days * 86_400 + delta.seconds) * 1_000_000
                  + delta.microseconds) * 1000
    return out


def public_instants(
    step_starts_utc: Sequence[datetime],
    latitude_deg: float,
    longitude_deg: float,
    sun_below_deg: float = DEFAULT_SUN_BELOW_DEG,
    *,
    t_step_h: float | None = None,
) -> BoolArray:
    """Which steps are public: the sun stays more than ``sun_below_deg`` below the horizon
    for the whole step (module docstring).

    Parameters
    ----------
    step_starts_utc : start of each step, timezone-aware (any UTC offset)
    latitude_deg, longitude_deg : the PV source's location [deg] (north, east positive)
    sun_below_deg : depression of the sun below the horizon [deg], in [0, 90]
    t_step_h : step length [h]; None: the smallest spacing of the step starts (needs at
        least two steps)

    Returns
    -------
    numpy.ndarray
        bool, one per step: True where the step is public (released as 0, no noise)

    Raises
    ------
    PrivacyParameterError
        naming ``latitude``, ``longitude``, ``sun_below_deg``, ``t_step_h`` or
        ``timestamp``.
    """
    lat, lon = _check_location(latitude_deg, longitude_deg)
    if isinstance(sun_below_deg, bool) or not isinstance(sun_below_deg, int | float) or not (
            math.isfinite(sun_below_deg) and 0.0 <= sun_below_deg <= 90.0):
        raise PrivacyParameterError(
            "sun_below_deg", f"must be a number of degrees in [0, 90], got {sun_below_deg!r}")
    starts = _instants_ns(step_starts_utc)
    if starts.size == 0:
        return np.zeros(0, dtype=np.bool_)
    step_ns = _step_ns(starts, t_step_h)
    samples = max(1, math.ceil(step_ns / 3.6e12 / SAMPLE_SPACING_H))
    offsets = np.round(np.linspace(0.0, float(step_ns), samples + 1)).astype(np.int64)
    grid = (starts[:, None] + offsets[None, :]).ravel()
    elevation = _apparent_elevation_deg(grid, lat, lon).reshape(starts.size, samples + 1)
    public: BoolArray = np.all(elevation < -float(sun_below_deg), axis=1)
    return public


def _step_ns(starts: npt.NDArray[np.int64], t_step_h: float | None) -> int:
    if t_step_h is None:
        if starts.size < 2:
            raise PrivacyParameterError("t_step_h", "is needed for a single step")
        spacing = np.diff(np.sort(starts))
        positive = spacing[spacing > 0]
        if positive.size == 0:
            raise PrivacyParameterError("timestamp", "all steps start at the same instant")
        return int(positive.min())
    if isinstance(t_step_h, bool) or not isinstance(t_step_h, int | float) or not (
            math.isfinite(t_step_h) and 0.0 < t_step_h <= 24.0):
        raise PrivacyParameterError("t_step_h", f"must be in (0, 24] hours, got {t_step_h!r}")
    return round(float(t_step_h) * 3.6e12)


def steps_per_day_private(
    step_starts_utc: Sequence[datetime],
    t_step_h: float,
    latitude_deg: float | None = None,
    longitude_deg: float | None = None,
    sun_below_deg: float = DEFAULT_SUN_BELOW_DEG,
) -> int:
    """Most private (non-public) steps any 24-hour window around the run holds.

    The run's step grid is extended by one day on each side (public geometry: no data is
    read) and every 24-hour window of it is counted, so a run shorter than a day is
    counted as the whole day it would be part of. Without a location every step is
    private: the number of steps per 24 hours.

    Parameters
    ----------
    step_starts_utc : the run's step starts, timezone-aware, evenly spaced by ``t_step_h``
    t_step_h : step length [h], in (0, 24]
    latitude_deg, longitude_deg : the source's location [deg], or both None
    sun_below_deg : as :func:`public_instants`

    Returns
    -------
    int
        private steps in the worst 24-hour window (>= 0)
    """
    step_ns = _step_ns(np.zeros(1, dtype=np.int64), t_step_h)
    per_day = max(1, math.ceil(24 * 3.6e12 / step_ns * (1.0 - 1e-9)))
    if latitude_deg is None and longitude_deg is None:
        return per_day
    if latitude_deg is None or longitude_deg is None:
        raise PrivacyParameterError("location", "needs both latitude and longitude")
    starts = _instants_ns(step_starts_utc)
    if starts.size == 0:
        return 0
    first, last = int(starts.min()), int(starts.max())
    grid_ns = np.arange(first - per_day * step_ns, last + per_day * step_ns + 1, step_ns,
                        dtype=np.int64)
    grid = [_EPOCH_UTC + timedelta(microseconds=int(ns) // 1000) for ns in grid_ns]
    private = ~public_instants(grid, latitude_deg, longitude_deg, sun_below_deg,
                               t_step_h=t_step_h)
    window = np.convolve(private.astype(np.int64), np.ones(per_day, dtype=np.int64),
                         mode="valid")
    return int(window.max(initial=0))


def steps_per_day_private_on(
    date_utc: datetime, t_step_h: float, latitude_deg: float, longitude_deg: float,
    sun_below_deg: float = DEFAULT_SUN_BELOW_DEG,
) -> int:
    """:func:`steps_per_day_private` of a run of one day of steps starting at
    ``date_utc`` (aware)."""
    step = timedelta(hours=float(t_step_h))
    n = max(1, math.ceil(24.0 / float(t_step_h) * (1.0 - 1e-9)))
    return steps_per_day_private([date_utc + i * step for i in range(n)], t_step_h,
                                 latitude_deg, longitude_deg, sun_below_deg)


_EPOCH_UTC = datetime.fromisoformat("1970-01-01T00:00:00+00:00")


__all__ = ["DEFAULT_SUN_BELOW_DEG", "public_instants", "steps_per_day_private",
           "steps_per_day_private_on"]
