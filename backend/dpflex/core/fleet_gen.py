"""Seeded heterogeneous fleets around typical residential values (docs/model.md, Thermal model).

Typical values: Mathieu, Koch and Callaway (2013), R ≈ 2 °C/kW, C ≈ 10 kWh/°C,
cop ≈ 2.5, thermal power cop · P ≈ 14 kW; comfort band 22.5–23.5 °C and set-point
23.0 °C as in Dong et al. (ORNL).
"""

from __future__ import annotations

import math
import operator

import numpy as np

from dpflex.core.errors import InvalidParameterError
from dpflex.core.fleet import Fleet

#: Envelope thermal resistance R [°C/kW].
TYPICAL_THERMAL_RESISTANCE_C_PER_KW = 2.0
#: Thermal capacitance C [kWh/°C].
TYPICAL_THERMAL_CAPACITANCE_KWH_PER_C = 10.0
#: Cooling coefficient of performance [-].
TYPICAL_COP = 2.5
#: Cooling power delivered when ON, cop · P [kW thermal]; P = 14 / 2.5 = 5.6 kW electric.
TYPICAL_THERMAL_POWER_KW = 14.0
#: Effective solar aperture A [m²]; q_solar = A · GHI / 1000 [kW].
TYPICAL_SOLAR_APERTURE_M2 = 3.0
#: Constant internal heat gain [kW].
TYPICAL_INTERNAL_GAIN_KW = 1.0
#: Comfort band (the paper) [°C].
DEFAULT_TEMP_MIN_C = 22.5
DEFAULT_TEMP_MAX_C = 23.5
#: Comfort set-point X_r (the paper) [°C].
DEFAULT_TEMP_SETPOINT_C = 23.0
#: Initial indoor temperatures are drawn uniformly in this range, inside the band [°C].
DEFAULT_TEMP_INITIAL_LOW_C = 22.6
DEFAULT_TEMP_INITIAL_HIGH_C = 23.4
#: Relative half-width of the uniform draws around the typical values [-].
DEFAULT_SPREAD = 0.10

#: Minimum number of digits of the building ids ("b0001"); more for fleets of 10000+.
ID_MIN_DIGITS = 4


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    v = float(value)
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise InvalidParameterError(
            name, f"must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value!r}"
        )
    return v


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise InvalidParameterError(name, f"must be a finite number, got {value!r}")
    return v


def _integer(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool):
        raise InvalidParameterError(name, f"must be an integer, got {value!r}")
    try:
        n = operator.index(value)
    except TypeError:
        raise InvalidParameterError(name, f"must be an integer, got {value!r}") from None
    if n < minimum:
        raise InvalidParameterError(name, f"must be >= {minimum}, got {n}")
    return n


def generate_fleet(  # noqa: PLR0913  one keyword per documented distribution of a generated fleet, each with its default
    n_buildings: int,
    *,
    seed: int,
    spread: float = DEFAULT_SPREAD,
    thermal_resistance_c_per_kw: float = TYPICAL_THERMAL_RESISTANCE_C_PER_KW,
    thermal_capacitance_kwh_per_c: float = TYPICAL_THERMAL_CAPACITANCE_KWH_PER_C,
    cop: float = TYPICAL_COP,
    thermal_power_kw: float = TYPICAL_THERMAL_POWER_KW,
    solar_aperture_m2: float = TYPICAL_SOLAR_APERTURE_M2,
    internal_gain_kw: float = TYPICAL_INTERNAL_GAIN_KW,
    temp_min_c: float = DEFAULT_TEMP_MIN_C,
    temp_max_c: float = DEFAULT_TEMP_MAX_C,
    temp_setpoint_c: float = DEFAULT_TEMP_SETPOINT_C,
    temp_initial_low_c: float = DEFAULT_TEMP_INITIAL_LOW_C,
    temp_initial_high_c: float = DEFAULT_TEMP_INITIAL_HIGH_C,
) -> Fleet:
    """Draw a reproducible heterogeneous fleet.

    Each of R, C, cop, thermal power cop · P, solar aperture and internal gain is drawn
    independently and uniformly in ``[typical · (1 − spread), typical · (1 + spread)]``;
    the electric power is derived, ``hvac_power_kw = thermal power / cop`` (so it ranges
    wider than ±spread around 5.6 kW, while cop · P stays within ±spread of 14 kW). The
    initial temperature is uniform in ``[temp_initial_low_c, temp_initial_high_c]``; the
    comfort band and set-point are the same for every building.

    Building ``j`` (0-based) uses draws ``7 j … 7 j + 6`` of one ``numpy`` PCG64 stream,
    so a smaller fleet with the same seed is the prefix of a larger one.

    Parameters
    ----------
    n_buildings : number of buildings, >= 1
    seed : seed of ``numpy.random.default_rng``, an integer >= 0
    spread : relative half-width of the uniform draws, 0 <= spread < 1 [-]
    thermal_resistance_c_per_kw : typical R [°C/kW], > 0
    thermal_capacitance_kwh_per_c : typical C [kWh/°C], > 0
    cop : typical coefficient of performance [-], > 0
    thermal_power_kw : typical cooling power cop · P [kW thermal], > 0
    solar_aperture_m2 : typical solar aperture [m²], >= 0
    internal_gain_kw : typical internal gain [kW], >= 0
    temp_min_c, temp_max_c : comfort band [°C], temp_min_c < temp_max_c
    temp_setpoint_c : set-point [°C], inside the band
    temp_initial_low_c, temp_initial_high_c : range of the initial temperature [°C],
        low <= high (it may extend outside the band)

    Returns
    -------
    Fleet : ids ``"b0001"``, ``"b0002"``, …, zero-padded to
        ``max(4, len(str(n_buildings)))`` digits

    Raises
    ------
    InvalidParameterError
        Any parameter outside its domain; ``parameter`` names it.
    """
    n = _integer("n_buildings", n_buildings, 1)
    seed_int = _integer("seed", seed, 0)
    spread_f = _finite("spread", spread)
    if not 0.0 <= spread_f < 1.0:
        raise InvalidParameterError("spread", f"must satisfy 0 <= spread < 1, got {spread!r}")
    typical = np.array(
        [
            _positive("thermal_resistance_c_per_kw", thermal_resistance_c_per_kw),
            _positive("thermal_capacitance_kwh_per_c", thermal_capacitance_kwh_per_c),
            _positive("cop", cop),
            _positive("thermal_power_kw", thermal_power_kw),
            _positive("solar_aperture_m2", solar_aperture_m2, allow_zero=True),
            _positive("internal_gain_kw", internal_gain_kw, allow_zero=True),
        ]
    )
    t_min = _finite("temp_min_c", temp_min_c)
    t_max = _finite("temp_max_c", temp_max_c)
    if not t_min < t_max:
        raise InvalidParameterError(
            "temp_min_c", f"must be below temp_max_c ({t_max}), got {t_min}"
        )
    t_set = _finite("temp_setpoint_c", temp_setpoint_c)
    if not t_min <= t_set <= t_max:
        raise InvalidParameterError(
            "temp_setpoint_c", f"must lie in [{t_min}, {t_max}] °C, got {t_set}"
        )
    t0_low = _finite("temp_initial_low_c", temp_initial_low_c)
    t0_high = _finite("temp_initial_high_c", temp_initial_high_c)
    if not t0_low <= t0_high:
        raise InvalidParameterError(
            "temp_initial_low_c",
            f"must not exceed temp_initial_high_c ({t0_high}), got {t0_low}",
        )

    rng = np.random.default_rng(seed_int)
    u = rng.random((n, typical.size + 1))  # row j: the draws of building j
    params = typical * (1.0 - spread_f + 2.0 * spread_f * u[:, : typical.size])
    resistance, capacitance, cop_j, thermal, aperture, gain = np.ascontiguousarray(params.T)
    temp_initial = t0_low + (t0_high - t0_low) * u[:, typical.size]

    width = max(ID_MIN_DIGITS, len(str(n)))
    return Fleet(
        building_id=tuple(f"b{j + 1:0{width}d}" for j in range(n)),
        thermal_resistance_c_per_kw=resistance,
        thermal_capacitance_kwh_per_c=capacitance,
        hvac_power_kw=thermal / cop_j,
        cop=cop_j,
        solar_aperture_m2=aperture,
        internal_gain_kw=gain,
        temp_min_c=np.full(n, t_min),
        temp_max_c=np.full(n, t_max),
        temp_setpoint_c=np.full(n, t_set),
        temp_initial_c=temp_initial,
    )
