"""Each unit's state at t_k from its telemetry (docs/live.md, Deciding step k, 2).

A unit is *fresh* while its last reading is at most ``stale_after_steps`` steps old (its
temperature at t_k is that reading propagated), *stale* once it is older (planned at its
thermostat's state, no command), *offline* once it is older than ``offline_after_steps``
steps or the unit never reported (excluded, alarmed).

The temperature at t_k is the last reading T(τ), τ <= t_k, propagated by the unit's own
1R1C model (docs/model.md, Thermal model) under the states it held and the weather of
each step: the rest of the step τ falls in by the continuous solution over that fraction
(inputs held over the step), then whole steps by the exact discretisation. A reading valid
at t_k is returned as it is; one on a boundary goes through whole steps only, so it gives
exactly what the simulation's plant gives.
"""

from __future__ import annotations

import enum

import numpy as np
import numpy.typing as npt

from ..errors import InvalidParameterError
from ..thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]
ObjectArray = npt.NDArray[np.object_]


class UnitStatus(enum.StrEnum):
    """What a unit's telemetry allows at a step."""

    FRESH = "fresh"
    STALE = "stale"
    OFFLINE = "offline"


def classify(last_valid_s: npt.ArrayLike, t_k_s: float, t_step_h: float,
             stale_after_steps: int, offline_after_steps: int) -> ObjectArray:
    """(N,) :class:`UnitStatus` of each unit at t_k from the instant of its last reading
    ``last_valid_s`` (N,) [s since the epoch; nan: none] and t_k [s].

    Age a = t_k - τ: fresh when a <= stale_after_steps · Δ, stale when a <=
    offline_after_steps · Δ, offline beyond (or without any reading)."""
    if not (isinstance(stale_after_steps, int) and isinstance(offline_after_steps, int)
            and 1 <= stale_after_steps <= offline_after_steps):
        raise InvalidParameterError(
            "stale_after_steps", "needs 1 <= stale_after_steps <= offline_after_steps, got "
            f"{stale_after_steps!r} and {offline_after_steps!r}")
    last = np.asarray(last_valid_s, dtype=np.float64)
    age_s = float(t_k_s) - last
    if np.any(age_s < 0):
        raise InvalidParameterError("last_valid_s", "a reading is later than t_k")
    step_s = round(t_step_h * 3600.0, 6)
    known = np.isfinite(last)
    level = np.zeros(last.shape, dtype=np.int64)  # 0 offline, 1 stale, 2 fresh
    level[known & (age_s <= offline_after_steps * step_s)] = 1
    level[known & (age_s <= stale_after_steps * step_s)] = 2
    order = (UnitStatus.OFFLINE, UnitStatus.STALE, UnitStatus.FRESH)
    out = np.empty(last.shape, dtype=object)
    for i, value in enumerate(level):
        out[i] = order[value]
    return out


def estimate_temperatures_c(
    model: DiscreteThermalModel, last_temp_c: npt.ArrayLike, last_valid_s: npt.ArrayLike,
    t_k_s: float, hvac_on: npt.ArrayLike, drive_c: npt.ArrayLike,
) -> FloatArray:
    """(N,) indoor temperature at t_k [°C] (nan where the unit has no reading).

    Parameters
    ----------
    model : the fleet's model for the step length Δ
    last_temp_c, last_valid_s : (N,) each unit's last reading and its instant τ <= t_k
        [°C], [s since the epoch] (nan: none)
    t_k_s : t_k [s since the epoch]
    hvac_on : (M, N) the state each unit held during each of the M steps before t_k
        (the commanded states, or the thermostat's) [0/1]
    drive_c : (M, N) those steps' free-response input, ``model.drive_c`` of their
        weather (measured, or forecast where the meter was silent) [°C]

    Step i of the M spans [t_k - (M - i)Δ, t_k - (M - i - 1)Δ); every τ must lie in
    [t_k - MΔ, t_k].
    """
    temp = np.asarray(last_temp_c, dtype=np.float64).copy()
    tau = np.asarray(last_valid_s, dtype=np.float64)
    u = np.asarray(hvac_on, dtype=np.float64)
    drive = np.asarray(drive_c, dtype=np.float64)
    n = model.fleet.size
    if temp.shape != (n,) or tau.shape != (n,):
        raise InvalidParameterError("last_temp_c", f"needs {n} values per unit")
    m = u.shape[0]
    if u.shape != (m, n) or drive.shape != (m, n):
        raise InvalidParameterError("hvac_on", f"hvac_on and drive_c need shape (M, {n}), "
                                               f"got {u.shape} and {drive.shape}")
    step_s = round(model.t_step_h * 3600.0, 6)  # whole-minute steps: exact boundaries
    first_s = float(t_k_s) - m * step_s
    known = np.isfinite(tau) & np.isfinite(temp)
    if np.any(tau[known] > t_k_s) or np.any(tau[known] < first_s):
        raise InvalidParameterError(
            "last_valid_s", f"every reading must lie in the {m} steps before t_k")
    fleet = model.fleet
    rc_h = fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c
    for i in range(m):
        start_s = first_s + i * step_s
        end_s = start_s + step_s
        whole = known & (tau <= start_s)
        if whole.any():
            stepped = model.step_c(temp, u[i], drive[i])
            temp = np.where(whole, stepped, temp)
        part = known & (tau > start_s) & (tau < end_s)
        if part.any():
            rest_h = (end_s - tau[part]) / 3600.0
            a_rest = np.exp(-rest_h / rc_h[part])
            share = (1.0 - a_rest) / (1.0 - model.decay[part])
            forcing = drive[i, part] - model.cooling_drop_c[part] * u[i, part]
            temp[part] = a_rest * temp[part] + share * forcing
    return np.where(known, temp, np.nan)


def steps_drive_c(model: DiscreteThermalModel, temp_outdoor_c: npt.ArrayLike,
                  ghi_w_m2: npt.ArrayLike, forecast_temp_outdoor_c: npt.ArrayLike,
                  forecast_ghi_w_m2: npt.ArrayLike) -> FloatArray:
    """(M, N) the free-response input of M steps from their measured mean weather (M,)
    [°C], [W/m²], the forecast where the meter was silent (nan) [°C], [W/m²]."""
    t_out = np.asarray(temp_outdoor_c, dtype=np.float64)
    ghi = np.asarray(ghi_w_m2, dtype=np.float64)
    silent = ~(np.isfinite(t_out) & np.isfinite(ghi))
    t_out = np.where(silent, np.asarray(forecast_temp_outdoor_c, dtype=np.float64), t_out)
    ghi = np.where(silent, np.asarray(forecast_ghi_w_m2, dtype=np.float64), ghi)
    return model.drive_c(t_out, ghi)
