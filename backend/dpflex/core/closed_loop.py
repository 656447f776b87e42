"""Receding-horizon closed loop over a whole profile."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .control import Controller, StepContext, StepStats
from .envelope import unit_freedom
from .errors import InvalidParameterError, RunCancelledError
from .fleet import Fleet
from .profile import Profile
from .thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]

ProgressCallback = Callable[[int, int], None]
CancelCheck = Callable[[], bool]


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """What a closed-loop run did, step by step.

    Attributes
    ----------
    hvac_on : (K, N) decision held during each step [0/1]
    temp_indoor_c : (K + 1, N) indoor temperature at the start of each step, and after the
        last [°C]
    reference_kw : (K,) reference the fleet was asked to consume [kW]
    fleet_power_kw : (K,) Σ_j P_j u_j [kW]
    envelope_min_kw, envelope_max_kw : (K,) flexibility envelope [kW]
    step_stats : one StepStats per step
    wall_s : wall time of the whole loop [s]
    """

    hvac_on: npt.NDArray[np.int8]
    temp_indoor_c: FloatArray
    reference_kw: FloatArray
    fleet_power_kw: FloatArray
    envelope_min_kw: FloatArray
    envelope_max_kw: FloatArray
    step_stats: tuple[StepStats, ...]
    wall_s: float
    controller: str
    horizon_steps: int

    @property
    def tracking_error_kw(self) -> FloatArray:
        """fleet_power_kw - reference_kw [kW]."""
        return self.fleet_power_kw - self.reference_kw

    @property
    def steps(self) -> int:
        return int(self.hvac_on.shape[0])


def simulate_closed_loop(
    fleet: Fleet,
    profile: Profile,
    reference_kw: npt.ArrayLike,
    controller: Controller,
    *,
    progress: ProgressCallback | None = None,
    should_cancel: CancelCheck | None = None,
) -> ClosedLoopResult:
    """Run ``controller`` over every step of ``profile``; apply only each first decision.

    The controller sees the reference and the weather over its horizon (perfect forecasts,
    as in the paper). ``progress(step, steps)`` is called after each step;
    ``should_cancel()`` is checked before each step, and handed to the controller, which
    checks it inside the step; True ends the loop with RunCancelledError.
    """
    ref = np.asarray(reference_kw, dtype=np.float64)
    n_steps = profile.steps
    if ref.shape != (n_steps,):
        raise InvalidParameterError("reference_kw", f"needs {n_steps} values, got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise InvalidParameterError("reference_kw", "must be finite")
    t0 = time.perf_counter()
    model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    controller.reset(model)
    temps = np.empty((n_steps + 1, fleet.size))
    temps[0] = fleet.temp_initial_c
    hvac_on = np.zeros((n_steps, fleet.size), dtype=np.int8)
    env_min = np.zeros(n_steps)
    env_max = np.zeros(n_steps)
    stats: list[StepStats] = []
    power = fleet.hvac_power_kw
    for k in range(n_steps):
        if should_cancel is not None and should_cancel():
            raise RunCancelledError(f"cancelled before step {k} of {n_steps}")
        end = min(k + max(controller.horizon_steps, 1), n_steps)
        freedom = unit_freedom(model, temps[k], drive[k])
        env_min[k] = power[freedom.must_on].sum()
        env_max[k] = power[~freedom.must_off].sum()
        ctx = StepContext(k, temps[k], drive[k:end], ref[k:end], freedom, should_cancel)
        decision = controller.decide(ctx)
        hvac_on[k] = decision.hvac_on
        stats.append(decision.stats)
        temps[k + 1] = model.step_c(temps[k], hvac_on[k], drive[k])
        if progress is not None:
            progress(k + 1, n_steps)
    return ClosedLoopResult(
        hvac_on=hvac_on,
        temp_indoor_c=temps,
        reference_kw=ref,
        fleet_power_kw=hvac_on @ power,
        envelope_min_kw=env_min,
        envelope_max_kw=env_max,
        step_stats=tuple(stats),
        wall_s=time.perf_counter() - t0,
        controller=controller.name,
        horizon_steps=controller.horizon_steps,
    )
