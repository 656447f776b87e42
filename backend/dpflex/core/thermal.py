"""One-state building thermal model, discretised exactly (docs/model.md, Thermal model).

    C dT/dt = (T_out - T)/R + q_solar + q_int - u · cop · P

With the inputs held over a step of ``t_step_h`` hours (zero-order hold)::

    a = exp(-t_step_h / (R C))
    T(k+1) = a T(k) + (1 - a) (T_out(k) + R (q_solar(k) + q_int - u(k) cop P))

Every function is vectorised over the fleet (last axis = building).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .fleet import Fleet

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class DiscreteThermalModel:
    """The fleet's exact discrete-time model for one step length.

    Attributes
    ----------
    decay : a = exp(-t_step_h / (R C)) per building [-]
    cooling_drop_c : temperature drop one ON step causes, (1 - a) R cop P [°C]
    t_step_h : step length [h]
    """

    fleet: Fleet
    t_step_h: float
    decay: FloatArray
    cooling_drop_c: FloatArray

    @classmethod
    def for_fleet(cls, fleet: Fleet, t_step_h: float) -> DiscreteThermalModel:
        if not t_step_h > 0:
            raise ValueError("t_step_h must be > 0")
        rc_h = fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c
        decay = np.exp(-t_step_h / rc_h)
        drop = (1.0 - decay) * fleet.thermal_resistance_c_per_kw * fleet.thermal_power_kw
        return cls(fleet, float(t_step_h), decay, drop)

    def drive_c(self, temp_outdoor_c: npt.ArrayLike, ghi_w_m2: npt.ArrayLike) -> FloatArray:
        """Free-response input term (1 - a) (T_out + R (q_solar + q_int)) [°C].

        ``temp_outdoor_c`` and ``ghi_w_m2`` are scalars or arrays of shape (K,); the result
        has shape (N,) or (K, N).
        """
        f = self.fleet
        t_out = np.asarray(temp_outdoor_c, dtype=np.float64)[..., None]
        ghi = np.asarray(ghi_w_m2, dtype=np.float64)[..., None]
        q_solar_kw = f.solar_aperture_m2 * ghi / 1000.0
        heat_c = t_out + f.thermal_resistance_c_per_kw * (q_solar_kw + f.internal_gain_kw)
        return np.asarray((1.0 - self.decay) * heat_c, dtype=np.float64)

    def step_c(
        self, temp_c: npt.ArrayLike, hvac_on: npt.ArrayLike, drive_c: npt.ArrayLike
    ) -> FloatArray:
        """Temperature at the end of a step [°C] from the temperature at its start."""
        u = np.asarray(hvac_on, dtype=np.float64)
        return np.asarray(
            self.decay * np.asarray(temp_c) + np.asarray(drive_c) - self.cooling_drop_c * u,
            dtype=np.float64,
        )


def step_temperature_c(
    fleet: Fleet,
    temp_c: npt.ArrayLike,
    hvac_on: npt.ArrayLike,
    temp_outdoor_c: float,
    ghi_w_m2: float,
    t_step_h: float,
) -> FloatArray:
    """Indoor temperature after one step of ``t_step_h`` hours [°C] (docs/model.md)."""
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    return model.step_c(temp_c, hvac_on, model.drive_c(temp_outdoor_c, ghi_w_m2))


def simulate_temperature_c(
    fleet: Fleet,
    hvac_on: npt.ArrayLike,
    temp_outdoor_c: npt.ArrayLike,
    ghi_w_m2: npt.ArrayLike,
    t_step_h: float,
    temp_initial_c: npt.ArrayLike | None = None,
) -> FloatArray:
    """Indoor temperatures under a given on/off schedule.

    Parameters
    ----------
    hvac_on : (K, N) decisions held during each step [0/1]
    temp_outdoor_c, ghi_w_m2 : (K,) weather during each step [°C], [W/m²]
    temp_initial_c : (N,) start temperatures [°C]; the fleet's by default

    Returns
    -------
    (K + 1, N) temperatures at the start of each step and after the last one [°C]
    """
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    u = np.asarray(hvac_on, dtype=np.float64)
    drive = model.drive_c(temp_outdoor_c, ghi_w_m2)
    temps = np.empty((u.shape[0] + 1, fleet.size))
    temps[0] = fleet.temp_initial_c if temp_initial_c is None else temp_initial_c
    for k in range(u.shape[0]):
        temps[k + 1] = model.step_c(temps[k], u[k], drive[k])
    return temps
