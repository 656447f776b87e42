"""Small hand-made fleets and profiles shared by the tests (importable as `factories`)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np

from dpflex.core.fleet import Fleet
from dpflex.core.forecast import PerfectForecaster
from dpflex.core.profile import Profile


def make_fleet(n: int, *, seed: int = 0, temp_initial_c: float | None = None) -> Fleet:
    """A heterogeneous fleet of ``n`` buildings (±10 % around docs/model.md's typical values)."""
    rng = np.random.default_rng(seed)

    def spread() -> np.ndarray:
        return rng.uniform(0.9, 1.1, n)

    cop = 2.5 * spread()
    temps = rng.uniform(22.6, 23.4, n) if temp_initial_c is None else np.full(n, temp_initial_c)
    return Fleet(
        tuple(f"b{i:03d}" for i in range(n)),
        thermal_resistance_c_per_kw=2.0 * spread(),
        thermal_capacitance_kwh_per_c=10.0 * spread(),
        hvac_power_kw=14.0 * spread() / cop,
        cop=cop,
        solar_aperture_m2=3.0 * spread(),
        internal_gain_kw=1.0 * spread(),
        temp_min_c=np.full(n, 22.5),
        temp_max_c=np.full(n, 23.5),
        temp_setpoint_c=np.full(n, 23.0),
        temp_initial_c=temps,
    )


def make_profile(temp_outdoor_c: np.ndarray, ghi_w_m2: np.ndarray, t_step_h: float) -> Profile:
    start = datetime(2016, 7, 1, tzinfo=UTC)
    stamps = tuple(start + timedelta(hours=t_step_h * k) for k in range(len(temp_outdoor_c)))
    pv = np.clip(np.asarray(ghi_w_m2) / 1000.0 * 20.0, 0, None)
    return Profile(stamps, pv, np.asarray(temp_outdoor_c), np.asarray(ghi_w_m2), t_step_h)




def perfect(profile: Profile) -> PerfectForecaster:
    """The paper's oracle forecaster for ``profile`` (the actual future)."""
    return PerfectForecaster(profile.pv_kw, profile.temp_outdoor_c, profile.ghi_w_m2)
