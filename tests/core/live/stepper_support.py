"""Shared inputs of the core live tests: a slice of the demo case, and the closed loop
driven through a LoopStepper by hand with the simulation's own inputs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dpflex.core.compressor import CompressorLimits
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet import Fleet
from dpflex.core.forecast.base import Forecaster, PastData, StepCalendar
from dpflex.core.forecast.spec import build_forecaster
from dpflex.core.live.stepper import LoopStepper, StepOutcome
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.scenarios.demo import demo_scenario


def profile_slice(p: Profile, a: int, b: int, pv_share: float = 1.0) -> Profile:
    """Steps a .. b - 1 of ``p``, its PV scaled by ``pv_share``."""
    return Profile(p.timestamp[a:b], p.pv_kw[a:b] * pv_share, p.temp_outdoor_c[a:b],
                   p.ghi_w_m2[a:b], p.t_step_h)


@dataclass(frozen=True, eq=False)
class Case:
    fleet: Fleet
    history: Profile
    profile: Profile
    reference_kw: np.ndarray
    noise_kw: np.ndarray
    control: ControlSpec
    limits: CompressorLimits

    def forecaster(self) -> Forecaster:
        parts = [self.history, self.profile]
        return build_forecaster(
            self.control.forecast, actual_pv_kw=np.concatenate([p.pv_kw for p in parts]),
            actual_temp_outdoor_c=np.concatenate([p.temp_outdoor_c for p in parts]),
            actual_ghi_w_m2=np.concatenate([p.ghi_w_m2 for p in parts]),
            horizon_steps=self.control.horizon_steps)

    def calendar(self) -> StepCalendar:
        return StepCalendar.of(self.history.timestamp + self.profile.timestamp,
                               self.profile.t_step_h, self.history.steps)

    def stepper(self, controller: object | None = None) -> LoopStepper:
        return LoopStepper(
            self.fleet, self.profile.t_step_h, controller or self.control.build(),  # type: ignore[arg-type]
            self.forecaster(), self.calendar(), compressor=self.limits,
            robust_margin=self.control.robust_margin, noise_kw=self.noise_kw)

    def past(self, k: int, temp_c: np.ndarray) -> PastData:
        """The actuals of every step before run step k (history included)."""
        g = self.history.steps + k
        pv = np.concatenate([self.history.pv_kw, self.profile.pv_kw])
        t_out = np.concatenate([self.history.temp_outdoor_c, self.profile.temp_outdoor_c])
        ghi = np.concatenate([self.history.ghi_w_m2, self.profile.ghi_w_m2])
        return PastData(pv[:g].copy(), t_out[:g].copy(), ghi[:g].copy(), float(np.mean(temp_c)))


def demo_case(n_buildings: int = 20, steps: int = 36, *, start: int = 0, forecast: str = "auto",
              min_on_minutes: float = 30.0, min_off_minutes: float = 20.0,
              deadline_s: float | None = None) -> Case:
    """Day 2 of the demo (10-min steps) from its step ``start`` on, everything before as
    history, on the first ``n_buildings`` buildings and their share of the PV and of ΔQ;
    seeded noise, MIQP, compressor limits."""
    sc = demo_scenario()
    fleet = sc.fleet.subset(np.arange(n_buildings))
    share = n_buildings / sc.fleet.size  # the PV of these buildings' share of the array
    history = profile_slice(sc.profile, 0, 144 + start, share)
    profile = profile_slice(sc.profile, 144 + start, 144 + start + steps, share)
    spec = PrivacySpec(epsilon=sc.epsilon, sensitivity_kw=sc.sensitivity_kw * share, seed=7)
    release = release_reference_kw(spec, profile.pv_kw)
    limits = CompressorLimits(np.full(n_buildings, min_on_minutes),
                              np.full(n_buildings, min_off_minutes))
    return Case(fleet, history, profile, np.asarray(release.reference_kw),
                np.asarray(release.noise_kw), ControlSpec(forecast=forecast, deadline_s=deadline_s),
                limits)


def drive_by_hand(case: Case, stepper: LoopStepper) -> tuple[list[StepOutcome], np.ndarray]:
    """The closed loop through ``stepper``: temperatures at t_k from the plant (the
    profile's actual weather), the past actuals, then observe with the actual weather."""
    model = DiscreteThermalModel.for_fleet(case.fleet, case.profile.t_step_h)
    drive = model.drive_c(case.profile.temp_outdoor_c, case.profile.ghi_w_m2)
    temps = np.empty((case.profile.steps + 1, case.fleet.size))
    temps[0] = case.fleet.temp_initial_c
    outcomes = []
    for k in range(case.profile.steps):
        out = stepper.decide(k, temps[k], case.past(k, temps[k]))
        temps[k + 1] = model.step_c(temps[k], out.hvac_on, drive[k])
        stepper.observe(k, out.hvac_on, float(case.profile.temp_outdoor_c[k]),
                        float(case.profile.ghi_w_m2[k]))
        outcomes.append(out)
    return outcomes, temps
