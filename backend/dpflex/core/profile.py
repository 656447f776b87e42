"""PV and weather profile, one entry per control step (docs/formats.md)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

PROFILE_REQUIRED_COLUMNS: tuple[str, ...] = ("timestamp", "pv_kw", "temp_outdoor_c", "ghi_w_m2")
PROFILE_OPTIONAL_COLUMNS: tuple[str, ...] = ("base_load_kw",)



def utc_offset_minutes(iso: str) -> int | None:
    """The UTC offset an ISO 8601 timestamp carries [min]; None without one (or
    unparsable): a profile's first timestamp gives its site's offset."""
    try:
        offset = datetime.fromisoformat(iso).utcoffset()
    except ValueError:
        return None
    return None if offset is None else round(offset.total_seconds() / 60)

@dataclass(frozen=True, eq=False)
class Profile:
    """Equally spaced profile of the aggregate PV and the weather.

    Attributes
    ----------
    timestamp : start of each step, timezone-aware
    pv_kw : aggregate PV power of the fleet [kW], >= 0
    temp_outdoor_c : outdoor air temperature [°C]
    ghi_w_m2 : global horizontal irradiance [W/m²]
    t_step_h : step length [h]
    base_load_kw : optional uncontrolled load [kW] (informational)
    negative_pv_clipped : how many negative PV cells the loader clipped to 0
    """

    timestamp: tuple[datetime, ...]
    pv_kw: FloatArray
    temp_outdoor_c: FloatArray
    ghi_w_m2: FloatArray
    t_step_h: float
    base_load_kw: FloatArray | None = None
    negative_pv_clipped: int = 0

    def __post_init__(self) -> None:
        n = len(self.timestamp)
        names = ["pv_kw", "temp_outdoor_c", "ghi_w_m2"]
        if self.base_load_kw is not None:
            names.append("base_load_kw")
        for name in names:
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,):
                raise ValueError(f"{name} has shape {arr.shape}, expected ({n},)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not self.t_step_h > 0:
            raise ValueError("t_step_h must be > 0")

    @property
    def steps(self) -> int:
        """Number of steps."""
        return len(self.timestamp)

    @property
    def t_step_min(self) -> float:
        """Step length [min]."""
        return self.t_step_h * 60.0

    def head(self, steps: int) -> Profile:
        """The first ``steps`` steps."""
        base = None if self.base_load_kw is None else self.base_load_kw[:steps]
        return Profile(
            self.timestamp[:steps],
            self.pv_kw[:steps],
            self.temp_outdoor_c[:steps],
            self.ghi_w_m2[:steps],
            self.t_step_h,
            base,
            self.negative_pv_clipped,
        )
