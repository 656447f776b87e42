"""Held and excluded units (docs/live.md, Live stepper): a held unit keeps its state and
its power is planned as base load; an excluded unit gets no command, no power and no
comfort term (the others are decided as on the fleet without it)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import InvalidParameterError
from dpflex.core.fleet import Fleet
from dpflex.core.forecast.base import PastData, PerfectForecaster, StepCalendar
from dpflex.core.greedy import GreedyController
from dpflex.core.live.stepper import LoopStepper
from factories import make_fleet

STEPS = 4
T_STEP_H = 1 / 6


def _stepper(fleet: Fleet, reference_kw: float, controller: object) -> LoopStepper:
    """A flat reference (PV known exactly, no noise), mild weather, no compressor limits."""
    stamps = [datetime(2024, 7, 1, 12, tzinfo=UTC) + timedelta(hours=T_STEP_H * k)
              for k in range(STEPS)]
    forecaster = PerfectForecaster(np.full(STEPS, reference_kw), np.full(STEPS, 30.0),
                                   np.full(STEPS, 600.0))
    return LoopStepper(fleet, T_STEP_H, controller, forecaster,  # type: ignore[arg-type]
                       StepCalendar.of(stamps, T_STEP_H, 0), noise_kw=np.zeros(STEPS))


def _past(temp_c: np.ndarray) -> PastData:
    empty = np.zeros(0)
    return PastData(empty, empty, empty, float(np.nanmean(temp_c)))


def _fleet() -> Fleet:
    return make_fleet(6, seed=3)


@pytest.mark.parametrize("name", ["greedy", "miqp"])
def test_a_held_unit_keeps_its_state_and_the_plan_takes_its_power_as_base_load(name):
    fleet = _fleet()
    power = fleet.hvac_power_kw
    reference = float(power[:3].sum())  # about three units' worth
    temp = fleet.temp_initial_c

    def build() -> object:
        return GreedyController() if name == "greedy" else ControlSpec().build()

    free = _stepper(fleet, reference, build()).decide(0, temp, _past(temp))
    on = np.flatnonzero(free.hvac_on)
    off = np.flatnonzero(free.hvac_on == 0)
    assert 0 < on.size < fleet.size
    held_on = np.zeros(fleet.size, dtype=bool)
    held_on[off[0]] = True  # a unit the plan leaves OFF, taken ON as it is
    out = _stepper(fleet, reference, build()).decide(0, temp, _past(temp), held_on=held_on)
    assert out.hvac_on[off[0]] == 1 and out.held[off[0]] and out.held.sum() == 1
    # its power is base load: the plan makes room for it (one unit fewer of the others),
    # not one unit more on top of the plan it would have made
    assert out.hvac_on.sum() == free.hvac_on.sum()
    assert out.envelope_min_kw >= power[off[0]]
    held_off = np.zeros(fleet.size, dtype=bool)
    held_off[on[0]] = True  # a unit the plan turns ON, taken OFF as it is
    out = _stepper(fleet, reference, build()).decide(0, temp, _past(temp), held_off=held_off)
    assert out.hvac_on[on[0]] == 0 and out.held[on[0]]
    assert out.hvac_on.sum() == free.hvac_on.sum()  # another unit takes its place
    assert out.envelope_max_kw <= power.sum() - power[on[0]] + 1e-9


def test_an_excluded_unit_gets_no_command_no_power_and_the_others_are_decided_without_it():
    fleet = _fleet()
    power = fleet.hvac_power_kw
    reference = float(power[:3].sum())
    temp = fleet.temp_initial_c.copy()
    gone = 2
    temp[gone] = np.nan  # offline: nothing known of it
    excluded = np.zeros(fleet.size, dtype=bool)
    excluded[gone] = True
    out = _stepper(fleet, reference, ControlSpec().build()).decide(
        0, temp, _past(temp), excluded=excluded)
    assert out.hvac_on[gone] == 0 and out.excluded[gone]
    assert out.plan is not None and not out.plan[gone].any()  # no power over the horizon
    assert np.isfinite(out.stats.objective)
    keep = np.flatnonzero(~excluded)
    sub = fleet.subset(keep)
    alone = _stepper(sub, reference, ControlSpec().build()).decide(
        0, temp[keep], _past(temp[keep]))
    assert np.array_equal(out.hvac_on[keep], alone.hvac_on)
    assert np.array_equal(out.plan[keep], alone.plan)


def test_no_mask_or_empty_masks_decide_exactly_as_without():
    fleet = _fleet()
    reference = float(fleet.hvac_power_kw[:3].sum())
    temp = fleet.temp_initial_c
    plain = _stepper(fleet, reference, ControlSpec().build()).decide(0, temp, _past(temp))
    none = np.zeros(fleet.size, dtype=bool)
    masked = _stepper(fleet, reference, ControlSpec().build()).decide(
        0, temp, _past(temp), held_on=none, held_off=none, excluded=none)
    assert np.array_equal(plain.hvac_on, masked.hvac_on)
    assert np.array_equal(plain.plan, masked.plan)
    assert plain.stats.objective == masked.stats.objective


def test_a_unit_in_two_masks_is_refused():
    fleet = _fleet()
    temp = fleet.temp_initial_c
    both = np.zeros(fleet.size, dtype=bool)
    both[0] = True
    stepper = _stepper(fleet, 10.0, GreedyController())
    with pytest.raises(InvalidParameterError, match="more than one"):
        stepper.decide(0, temp, _past(temp), held_on=both, excluded=both)
    with pytest.raises(InvalidParameterError, match="needs 6 values"):
        stepper.decide(0, temp, _past(temp), held_on=np.ones(3, dtype=bool))


def test_an_unknown_temperature_is_refused_unless_the_unit_is_excluded():
    fleet = _fleet()
    temp = fleet.temp_initial_c.copy()
    temp[1] = np.nan
    with pytest.raises(InvalidParameterError, match="temp_c"):
        _stepper(fleet, 10.0, GreedyController()).decide(0, temp, _past(temp))
    excluded = np.zeros(fleet.size, dtype=bool)
    excluded[1] = True
    out = _stepper(fleet, 10.0, GreedyController()).decide(0, temp, _past(temp),
                                                          excluded=excluded)
    assert out.hvac_on[1] == 0 and np.isnan(out.temp_predicted_c[1])
