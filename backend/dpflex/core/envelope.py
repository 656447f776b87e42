"""Flexibility envelope of the fleet at one step (docs/model.md, Flexibility envelope)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .thermal import DiscreteThermalModel

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class UnitFreedom:
    """Which units are forced at one step.

    must_on: OFF would end the step above temp_max_c, or the unit is locked ON (its ON
    spell is shorter than its minimum on time). must_off: ON would end it below
    temp_min_c (and OFF would not overheat it), or the unit is locked OFF. A lock wins
    over comfort (the limits are hard, the band soft): a unit locked OFF is must-OFF even
    when OFF overheats it, one locked ON is must-ON even when ON overcools it. The rest
    are free.
    """

    must_on: BoolArray
    must_off: BoolArray

    @property
    def free(self) -> BoolArray:
        return ~(self.must_on | self.must_off)


def unit_freedom(
    model: DiscreteThermalModel, temp_c: npt.ArrayLike, drive_c: npt.ArrayLike,
    locked_on: BoolArray | None = None, locked_off: BoolArray | None = None,
) -> UnitFreedom:
    """Classify each unit as must-ON, must-OFF or free for the step starting at ``temp_c``;
    ``locked_on`` / ``locked_off`` (N,) are the units compressor protection holds ON / OFF
    this step (:class:`.compressor.CompressorState`), None: none."""
    fleet = model.fleet
    temp_off = model.step_c(temp_c, 0.0, drive_c)
    temp_on = temp_off - model.cooling_drop_c
    must_on = temp_off > fleet.temp_max_c
    must_off = (temp_on < fleet.temp_min_c) & ~must_on
    if locked_on is not None and locked_off is not None:
        must_on = (must_on & ~locked_off) | locked_on
        must_off = (must_off & ~locked_on) | locked_off
    return UnitFreedom(must_on, must_off)


def flexibility_envelope_kw(
    model: DiscreteThermalModel, temp_c: npt.ArrayLike, drive_c: npt.ArrayLike,
    locked_on: BoolArray | None = None, locked_off: BoolArray | None = None,
) -> tuple[float, float]:
    """[Σ must-ON P, Σ (must-ON + free) P] for one step [kW]."""
    freedom = unit_freedom(model, temp_c, drive_c, locked_on, locked_off)
    power = model.fleet.hvac_power_kw
    return float(power[freedom.must_on].sum()), float(power[~freedom.must_off].sum())


def one_step_violation_c(
    model: DiscreteThermalModel, temp_c: npt.ArrayLike, drive_c: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Distance outside the band [°C] at the end of the step if OFF, and if ON.

    Works on (N,) or (K, N) arrays alike.
    """
    fleet = model.fleet
    temp_off = model.step_c(temp_c, 0.0, drive_c)
    temp_on = temp_off - model.cooling_drop_c

    def outside(t: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return np.maximum(t - fleet.temp_max_c, 0.0) + np.maximum(fleet.temp_min_c - t, 0.0)

    return outside(temp_off), outside(temp_on)


def avoidable_choices(
    model: DiscreteThermalModel, temp_c: npt.ArrayLike, drive_c: npt.ArrayLike
) -> tuple[BoolArray, BoolArray]:
    """(ON leaves the band while OFF keeps it, OFF leaves the band while ON keeps it).

    A controller that never takes such a choice never causes an avoidable violation. When
    both choices leave the band (long steps, capacity shortfall, cold drift) neither is
    ruled out and the soft penalty decides.
    """
    viol_off, viol_on = one_step_violation_c(model, temp_c, drive_c)
    return (viol_on > 0) & (viol_off == 0), (viol_off > 0) & (viol_on == 0)
