"""A fleet of buildings with on/off cooling units (docs/model.md, Thermal model)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Fleet CSV columns besides ``building_id``, in the order of docs/model.md, with their units.
FLEET_NUMERIC_COLUMNS: tuple[str, ...] = (
    "thermal_resistance_c_per_kw",
    "thermal_capacitance_kwh_per_c",
    "hvac_power_kw",
    "cop",
    "solar_aperture_m2",
    "internal_gain_kw",
    "temp_min_c",
    "temp_max_c",
    "temp_setpoint_c",
    "temp_initial_c",
)
FLEET_COLUMNS: tuple[str, ...] = ("building_id", *FLEET_NUMERIC_COLUMNS)
#: Optional fleet CSV columns (compressor protection and the state a run starts in); an
#: empty cell or a missing column is nan: the organisation's default (see
#: :mod:`.compressor`).
FLEET_OPTIONAL_COLUMNS: tuple[str, ...] = (
    "min_on_minutes",
    "min_off_minutes",
    "hvac_on_initial",
    "spell_initial_minutes",
    "max_starts_per_hour",
)


@dataclass(frozen=True, eq=False)
class Fleet:
    """Buildings of one aggregator; every array has one entry per building.

    Attributes
    ----------
    building_id : unique ids
    thermal_resistance_c_per_kw : R [°C/kW]
    thermal_capacitance_kwh_per_c : C [kWh/°C]
    hvac_power_kw : rated electric power when ON [kW]
    cop : cooling coefficient of performance [-]
    solar_aperture_m2 : effective solar aperture [m²]; q_solar = A · GHI / 1000 [kW]
    internal_gain_kw : constant internal gain [kW]
    temp_min_c, temp_max_c : comfort band [°C]
    temp_setpoint_c : comfort set-point X_r [°C]
    temp_initial_c : indoor temperature at the first step [°C]
    min_on_minutes, min_off_minutes : minimum on and off time of the unit [min]; nan: the
        organisation's default
    hvac_on_initial : state the unit is in when the run starts [0/1]; nan: OFF
    spell_initial_minutes : how long it has been in that state [min]; nan: long enough
        that nothing is locked
    max_starts_per_hour : most starts (OFF to ON) of the unit in any 60 minutes [1/h];
        nan: the organisation's default, else no limit
    """

    building_id: tuple[str, ...]
    thermal_resistance_c_per_kw: FloatArray
    thermal_capacitance_kwh_per_c: FloatArray
    hvac_power_kw: FloatArray
    cop: FloatArray
    solar_aperture_m2: FloatArray
    internal_gain_kw: FloatArray
    temp_min_c: FloatArray
    temp_max_c: FloatArray
    temp_setpoint_c: FloatArray
    temp_initial_c: FloatArray
    min_on_minutes: FloatArray = None  # type: ignore[assignment]  # None: all nan
    min_off_minutes: FloatArray = None  # type: ignore[assignment]
    hvac_on_initial: FloatArray = None  # type: ignore[assignment]
    spell_initial_minutes: FloatArray = None  # type: ignore[assignment]
    max_starts_per_hour: FloatArray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.building_id)
        for name in FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS:
            value = getattr(self, name)
            if value is None:
                value = np.full(n, np.nan)
            arr = np.asarray(value, dtype=np.float64)
            if arr.shape != (n,):
                raise ValueError(f"{name} has shape {arr.shape}, expected ({n},)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def size(self) -> int:
        """Number of buildings."""
        return len(self.building_id)

    @property
    def thermal_power_kw(self) -> FloatArray:
        """Cooling power delivered when ON, cop · P [kW thermal]."""
        return self.cop * self.hvac_power_kw

    def subset(self, index: npt.ArrayLike) -> Fleet:
        """The buildings at ``index`` (an int array or boolean mask), in that order."""
        idx = np.asarray(index)
        ids = tuple(np.asarray(self.building_id, dtype=object)[idx])
        return Fleet(ids, *(getattr(self, c)[idx]
                            for c in FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS))
