"""Physical ranges of fleet and profile values: what a real building, a real weather
record and a real PV fleet can be (docs/formats.md, Physical ranges). A value outside its
range is a typo or a unit error (W for kW, K for °C), never data, and would otherwise run
to a "succeeded" result with temperatures of 1e307 °C or noise absorbed by a 1e308 kW PV profile.

The bounds are deliberately generous: they refuse what cannot be physical, not what is
unusual. Every reader (:mod:`dpflex.io.fleet_csv`, :mod:`dpflex.io.profile_csv`) checks
them and names the row and column of the first value outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import timedelta

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class PhysicalRange:
    """``low <= value <= high`` (``low < value`` when ``low_open``), in ``unit``."""

    low: float
    high: float
    unit: str
    low_open: bool = False

    def contains(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        return math.isfinite(value) and above and value <= self.high

    def words(self) -> str:
        """The range as a message says it: ``'> 0 and <= 100 °C/kW'``."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{'>' if self.low_open else '>='} {self.low:g} and <= {self.high:g}{unit}"


INDOOR_TEMP_C = PhysicalRange(0.0, 50.0, "°C")
"""A comfort band or set-point a building is cooled to."""

FLEET_RANGES: dict[str, PhysicalRange] = {
    "thermal_resistance_c_per_kw": PhysicalRange(0.0, 100.0, "°C/kW", low_open=True),
    "thermal_capacitance_kwh_per_c": PhysicalRange(0.0, 10_000.0, "kWh/°C", low_open=True),
    "hvac_power_kw": PhysicalRange(0.0, 10_000.0, "kW", low_open=True),
    "cop": PhysicalRange(0.0, 15.0, "", low_open=True),
    "solar_aperture_m2": PhysicalRange(0.0, 10_000.0, "m²"),
    "internal_gain_kw": PhysicalRange(0.0, 10_000.0, "kW"),
    "temp_min_c": INDOOR_TEMP_C,
    "temp_max_c": INDOOR_TEMP_C,
    "temp_setpoint_c": INDOOR_TEMP_C,
    "temp_initial_c": PhysicalRange(-60.0, 80.0, "°C"),
}
"""Per fleet column. R ≈ 2 °C/kW, C ≈ 10 kWh/°C, P ≈ 5.6 kW, cop ≈ 2.5 are typical of a
house (docs/model.md, Thermal model); the upper bounds leave room for large commercial buildings.
A building may start outside its comfort band, not outside what a building can be."""

FLEET_OPTIONAL_RANGES: dict[str, PhysicalRange] = {
    "min_on_minutes": PhysicalRange(0.0, 240.0, "min"),
    "min_off_minutes": PhysicalRange(0.0, 240.0, "min"),
    "hvac_on_initial": PhysicalRange(0.0, 1.0, ""),
    "spell_initial_minutes": PhysicalRange(0.0, 1_000_000.0, "min"),
    "max_starts_per_hour": PhysicalRange(1.0, 60.0, "1/h"),
}
"""Per optional fleet column (compressor protection; ``hvac_on_initial`` is 0 or 1).
Thermostat lockouts and manufacturers' minimum run times are a few minutes to half an
hour; 240 min leaves room for large chillers."""

TELEMETRY_RANGES: dict[str, PhysicalRange] = {
    "temp_indoor_c": FLEET_RANGES["temp_initial_c"],
    "temp_setpoint_c": INDOOR_TEMP_C,
    "hvac_on": PhysicalRange(0.0, 1.0, ""),
    "hvac_runtime_fraction": PhysicalRange(0.0, 1.0, ""),
    "hvac_power_kw": FLEET_RANGES["hvac_power_kw"],
    "cop": FLEET_RANGES["cop"],
}
"""Per thermostat telemetry column: a measured indoor temperature is what a building can
be (as ``temp_initial_c``), a set-point what it is cooled to; ``hvac_on`` is 0 or 1."""

PV_KW = PhysicalRange(-1e7, 1e7, "kW")
"""Aggregate PV of a fleet, before negative (night draw) values are clipped to 0: at most
10 GW, far above any fleet the upload limit admits."""

PROFILE_RANGES: dict[str, PhysicalRange] = {
    "pv_kw": PV_KW,
    "temp_outdoor_c": PhysicalRange(-90.0, 60.0, "°C"),
    "ghi_w_m2": PhysicalRange(0.0, 2000.0, "W/m²"),
    "base_load_kw": PhysicalRange(0.0, 1e7, "kW"),
}
"""Per profile column. Outdoor air: the records on Earth are -89.2 and 56.7 °C. GHI:
the solar constant is 1361 W/m²; cloud enhancement briefly exceeds it, never 2000."""

T_STEP_MIN = timedelta(minutes=1)
T_STEP_MAX = timedelta(hours=1)
"""Step length bounds: the thermal model and the control problem are meant for steps of
1 min to 1 h (the paper uses 10 min)."""


def t_step_in_range(step: timedelta) -> bool:
    """True when a profile's step length is within [:data:`T_STEP_MIN`,
    :data:`T_STEP_MAX`]."""
    return T_STEP_MIN <= step <= T_STEP_MAX


def first_outside(values: npt.ArrayLike, allowed: PhysicalRange) -> int | None:
    """Index of the first value outside ``allowed``, or None."""
    arr = np.asarray(values, dtype=np.float64)
    above = arr > allowed.low if allowed.low_open else arr >= allowed.low
    bad = ~(np.isfinite(arr) & above & (arr <= allowed.high))
    return int(np.argmax(bad)) if bad.any() else None
