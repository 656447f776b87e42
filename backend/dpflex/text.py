"""Wording shared by error messages, figures and pages, and the small text forms the
commands read (a ``LAT,LON`` location); no HTTP, no SQL, nothing heavy to import."""

from __future__ import annotations

import math


def plural(n: int, noun: str) -> str:
    """``n`` and ``noun``, in the plural unless ``n`` is 1: "1 building", "6 buildings"."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


LOCATION_FORM = "LAT,LON in degrees (e.g. 39.74,-105.18)"
"""How a location is written on the command line."""


def parse_location(text: str) -> tuple[float, float]:
    """``"LAT,LON"`` [deg] -> (latitude, longitude), latitude in [-90, 90] and longitude
    in [-180, 180]; ValueError saying what is wrong (the caller names the option)."""
    parts = text.split(",")
    if len(parts) != 2:
        raise ValueError(f"must be {LOCATION_FORM}, got {text!r}")
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError as err:
        raise ValueError(f"must be {LOCATION_FORM}: two numbers, got {text!r}") from err
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise ValueError(f"latitude must lie in [-90, 90] degrees, got {parts[0].strip()!r}")
    if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
        raise ValueError(f"longitude must lie in [-180, 180] degrees, got "
                         f"{parts[1].strip()!r}")
    return lat, lon
