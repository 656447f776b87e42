"""Thermostat telemetry simulated from a fleet with known parameters: the truth the fit is
tested against.

Each building follows the thermal model (``docs/model.md``) on a fine time grid of
``fine_step_min`` minutes under a thermostat's deadband control acting on the true
temperature (ON above ``setpoint + deadband/2``, OFF below ``setpoint - deadband/2``),
with the profile's weather held over each profile step. Every ``sample_step_min``
minutes the thermostat reports the temperature quantised to ``quantum_f`` °F (0.5 °F, as
thermostats display) and the share of the next interval the unit ran; the reported
timestamps carry a uniform clock jitter of ±``jitter_s`` seconds and a share
``missing_share`` of the rows (never the first or the last) is missing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dpflex.core.fleet import Fleet
from dpflex.core.profile import Profile
from dpflex.core.thermal import DiscreteThermalModel

from .telemetry import BuildingTelemetry, profile_time_s

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ThermostatSpec:
    """How the simulated thermostats control and report.

    Attributes
    ----------
    deadband_c : full width of the deadband around the set-point [°C]
    fine_step_min : simulation step [min]; divides ``sample_step_min``
    sample_step_min : reporting interval [min]
    quantum_f : reported temperature resolution [°F]
    jitter_s : half-width of the uniform timestamp jitter [s]
    missing_share : share of the rows dropped at random [-]
    report_fraction : report ``hvac_runtime_fraction`` (True) or ``hvac_on`` 0/1 as the
        state held at the sample time (False)
    """

    deadband_c: float = 1.0
    fine_step_min: int = 1
    sample_step_min: int = 5
    quantum_f: float = 0.5
    jitter_s: float = 30.0
    missing_share: float = 0.03
    report_fraction: bool = True


def quantise_f(temp_c: FloatArray, quantum_f: float) -> FloatArray:
    """Temperatures rounded to ``quantum_f`` °F, back in °C."""
    if quantum_f <= 0:
        return np.asarray(temp_c, dtype=np.float64)
    temp_f = np.asarray(temp_c) * 9.0 / 5.0 + 32.0
    return np.asarray((np.round(temp_f / quantum_f) * quantum_f - 32.0) * 5.0 / 9.0)


def simulate_telemetry(
    fleet: Fleet,
    profile: Profile,
    *,
    seed: int,
    spec: ThermostatSpec | None = None,
    hvac_disabled: npt.ArrayLike | None = None,
    with_nameplate: bool = True,
) -> list[BuildingTelemetry]:
    """Telemetry of every building of ``fleet`` over the whole ``profile``.

    Parameters
    ----------
    fleet : the true parameters; ``temp_setpoint_c`` is each thermostat's set-point
    profile : the weather; its step must be a multiple of ``spec.fine_step_min``
    seed : seed of the jitter and of the missing rows
    spec : the thermostats (default :class:`ThermostatSpec`)
    hvac_disabled : boolean per building: a unit that never runs (never cycles)
    with_nameplate : give each building's ``hvac_power_kw`` and ``cop``

    Returns
    -------
    list of BuildingTelemetry, in fleet order
    """
    spec = spec or ThermostatSpec()
    rng = np.random.default_rng(seed)
    fine_h = spec.fine_step_min / 60.0
    per_profile = round(profile.t_step_min / spec.fine_step_min)
    per_sample = round(spec.sample_step_min / spec.fine_step_min)
    if per_profile * spec.fine_step_min != profile.t_step_min or per_sample < 1:
        raise ValueError("fine_step_min must divide the profile step and the sample step")
    model = DiscreteThermalModel.for_fleet(fleet, fine_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)  # (K, N)
    steps = profile.steps * per_profile
    n = fleet.size
    disabled = (np.zeros(n, dtype=bool) if hvac_disabled is None
                else np.asarray(hvac_disabled, dtype=bool))
    half = spec.deadband_c / 2.0
    upper = fleet.temp_setpoint_c + half
    lower = fleet.temp_setpoint_c - half
    temps = np.empty((steps + 1, n))
    on = np.zeros((steps, n))
    temp = np.array(fleet.temp_setpoint_c, dtype=np.float64)
    state = np.zeros(n, dtype=bool)
    temps[0] = temp
    for k in range(steps):
        state = np.where(temp > upper, True, np.where(temp < lower, False, state)) & ~disabled
        on[k] = state
        temp = model.step_c(temp, state, drive[k // per_profile])
        temps[k + 1] = temp
    samples = steps // per_sample
    sample_temp = quantise_f(temps[: samples * per_sample: per_sample], spec.quantum_f)
    runtime = on[: samples * per_sample].reshape(samples, per_sample, n).mean(axis=1)
    if not spec.report_fraction:
        runtime = on[: samples * per_sample: per_sample]
    t0 = profile_time_s(profile)[0]
    true_s = t0 + np.arange(samples) * spec.sample_step_min * 60.0
    out = []
    for j, bid in enumerate(fleet.building_id):
        keep = rng.random(samples) >= spec.missing_share
        keep[0] = keep[-1] = True
        jitter = rng.uniform(-spec.jitter_s, spec.jitter_s, samples)
        jitter[0] = max(jitter[0], 0.0)
        jitter[-1] = min(jitter[-1], 0.0)
        out.append(BuildingTelemetry(
            building_id=bid,
            time_s=(true_s + jitter)[keep],
            temp_indoor_c=sample_temp[keep, j],
            hvac_fraction=runtime[keep, j],
            hvac_power_kw=float(fleet.hvac_power_kw[j]) if with_nameplate else None,
            cop=float(fleet.cop[j]) if with_nameplate else None,
            temp_setpoint_c=np.full(int(keep.sum()), float(fleet.temp_setpoint_c[j])),
        ))
    return out
