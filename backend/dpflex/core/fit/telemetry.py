"""Thermostat telemetry of a fleet, and the profile's weather on its sample intervals.

A building's telemetry is a sequence of samples at times ``t_0 < t_1 < ...``. Sample k
gives the indoor temperature at ``t_k`` and the share of the interval ``[t_k, t_{k+1})``
during which the cooling unit ran (``hvac_on`` 0/1 is the same share rounded to the
state held over that interval): the zero-order hold of the thermal model
(``docs/model.md``) with steps of unequal length. Gaps (missing samples) make some
intervals longer; the fit decides which it bridges (:mod:`.thermal_fit`).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
import numpy.typing as npt

from dpflex.core.errors import InvalidParameterError
from dpflex.core.profile import Profile

FloatArray = npt.NDArray[np.float64]

SECONDS_PER_HOUR = 3600.0


@dataclass(frozen=True, eq=False)
class BuildingTelemetry:
    """One building's samples, in time order.

    Attributes
    ----------
    building_id : the building's id
    time_s : sample times, seconds since 1970-01-01 UTC [s], strictly increasing
    temp_indoor_c : measured indoor temperature at each sample [°C]
    hvac_fraction : share of ``[t_k, t_{k+1})`` the cooling unit ran [0-1]; the last
        sample's value has no interval and is not used
    hvac_power_kw : rated electric power when ON [kW], or None when the file lacks it
    cop : nameplate cooling coefficient of performance [-], or None
    temp_setpoint_c : thermostat set-point at each sample [°C], or None
    first_row : 1-based data row of the first sample in its file (for messages), or None
    """

    building_id: str
    time_s: FloatArray
    temp_indoor_c: FloatArray
    hvac_fraction: FloatArray
    hvac_power_kw: float | None = None
    cop: float | None = None
    temp_setpoint_c: FloatArray | None = None
    first_row: int | None = None

    def __post_init__(self) -> None:
        n = len(self.time_s)
        for name in ("time_s", "temp_indoor_c", "hvac_fraction", "temp_setpoint_c"):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=np.float64)
            if arr.shape != (n,):
                raise ValueError(f"{name} has shape {arr.shape}, expected ({n},)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if n < 2 or not np.all(np.diff(self.time_s) > 0):
            raise ValueError("time_s must hold at least 2 strictly increasing times")

    @property
    def samples(self) -> int:
        """Number of samples."""
        return len(self.time_s)

    @property
    def span_h(self) -> float:
        """Time from the first to the last sample [h]."""
        return float(self.time_s[-1] - self.time_s[0]) / SECONDS_PER_HOUR

    @property
    def nominal_step_h(self) -> float:
        """The median spacing of the samples [h]: the sampling interval."""
        return float(np.median(np.diff(self.time_s))) / SECONDS_PER_HOUR


def profile_time_s(profile: Profile) -> FloatArray:
    """Start of each profile step, seconds since 1970-01-01 UTC [s]."""
    return np.array([ts.astimezone(UTC).timestamp() for ts in profile.timestamp])


def _utc(seconds: float) -> str:
    return datetime.fromtimestamp(seconds, UTC).isoformat()


def interval_means(
    profile: Profile, profile_start_s: FloatArray, starts_s: FloatArray, ends_s: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Mean outdoor temperature and GHI over each interval ``[start, end)``.

    A profile step's value is the mean over ``[t, t + Δt)`` (held constant, as the model
    does); an interval's mean is the exact time-average of that step function.

    Parameters
    ----------
    profile : the weather
    profile_start_s : :func:`profile_time_s` of ``profile`` [s]
    starts_s, ends_s : interval bounds [s], inside the profile's span

    Returns
    -------
    (temp_outdoor_c, ghi_w_m2) : one mean per interval [°C], [W/m²]
    """
    step_s = profile.t_step_h * SECONDS_PER_HOUR
    edges = np.append(profile_start_s, profile_start_s[-1] + step_s)
    out = []
    for series in (profile.temp_outdoor_c, profile.ghi_w_m2):
        integral = np.concatenate(([0.0], np.cumsum(series * step_s)))
        width = ends_s - starts_s
        out.append((np.interp(ends_s, edges, integral) - np.interp(starts_s, edges, integral))
                   / width)
    return out[0], out[1]


def check_profile_covers(profile: Profile, building: BuildingTelemetry) -> None:
    """Raise ``InvalidParameterError`` (parameter ``profile``) unless the profile's steps
    cover the building's samples."""
    start = profile_time_s(profile)
    first, last = float(start[0]), float(start[-1] + profile.t_step_h * SECONDS_PER_HOUR)
    if building.time_s[0] < first or building.time_s[-1] > last:
        raise InvalidParameterError(
            "profile",
            f"the profile covers {_utc(first)} to {_utc(last)}, but building"
            f" '{building.building_id}' has telemetry from {_utc(building.time_s[0])} to"
            f" {_utc(building.time_s[-1])}: the weather must cover every sample",
        )
