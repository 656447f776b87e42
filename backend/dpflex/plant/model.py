"""The plant's physics: every building's 1R1C step under the measured weather
(docs/model.md, Thermal model), the same ``DiscreteThermalModel``
as the simulated runs, so a plant driven by a run's decisions reproduces its temperatures
bit for bit."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from dpflex.core.fleet import Fleet
from dpflex.core.profile import Profile
from dpflex.core.thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]
Int8Array = npt.NDArray[np.int8]


class PlantModel:
    """The fleet's indoor temperatures at the start of step ``k`` of the profile, moved one
    step at a time by the on/off states held during it.

    Attributes
    ----------
    k : the step whose start ``temp_c`` is (0-based profile row)
    temp_c : (N,) indoor temperature at the start of step k [°C]
    hvac_on : (N,) state each unit held during step k - 1 (before step 0: the fleet's
        ``hvac_on_initial``, OFF where not given) [0/1]
    """

    def __init__(self, fleet: Fleet, profile: Profile) -> None:
        self.fleet = fleet
        self.profile = profile
        self.model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
        # (K, N): one call over the profile, as the closed loop computes it
        self.drive_c: FloatArray = self.model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
        self.k = 0
        self.temp_c: FloatArray = np.array(fleet.temp_initial_c, dtype=np.float64)
        self.hvac_on: Int8Array = (np.nan_to_num(fleet.hvac_on_initial, nan=0.0) > 0.5
                                   ).astype(np.int8)

    @property
    def steps(self) -> int:
        """How many steps the profile's weather covers."""
        return self.profile.steps

    def advance(self, hvac_on: npt.ArrayLike) -> FloatArray:
        """Hold ``hvac_on`` (N,) over step k with its measured weather; the temperatures at
        the start of step k + 1 [°C]."""
        if self.k >= self.steps:
            raise IndexError(f"the profile has {self.steps} steps: no weather for step "
                             f"{self.k}")
        u = np.asarray(hvac_on, dtype=np.int8)
        if u.shape != (self.fleet.size,):
            raise ValueError(f"hvac_on has shape {u.shape}, expected ({self.fleet.size},)")
        self.temp_c = self.model.step_c(self.temp_c, u, self.drive_c[self.k])
        self.hvac_on = u.copy()
        self.k += 1
        return self.temp_c

    def meter_row(self, k: int) -> tuple[float, float, float]:
        """The meter's means over step ``k``: pv_kw [kW], temp_outdoor_c [°C], ghi_w_m2
        [W/m²] (the profile's row k)."""
        p = self.profile
        return float(p.pv_kw[k]), float(p.temp_outdoor_c[k]), float(p.ghi_w_m2[k])
