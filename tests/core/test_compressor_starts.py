"""Compressor protection, maximum starts per hour (docs/model.md, Compressor protection):
a hard limit for every controller (the MIQP's sequence filter, the greedy stack, the
envelope's must-OFF set), checked on the buildings.csv export by
:func:`spell_check.starts_over_limit`, written from the export format alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_compressor import CONTROLLERS, _case, _export

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.compressor import (
    CompressorDefaults,
    CompressorLimits,
    CompressorState,
    SpellState,
    start_summary,
    starts_in_hour,
)
from dpflex.core.controllers import ControlSpec
from dpflex.core.envelope import unit_freedom
from dpflex.core.errors import InvalidParameterError
from dpflex.core.privacy import PrivacySpec
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.services.run_execution import execute_run
from factories import make_fleet, perfect
from spell_check import starts_over_limit


def _limits(n: int, starts: float, minimum: float = 0.0) -> CompressorLimits:
    return CompressorLimits(np.full(n, minimum), np.full(n, minimum), np.full(n, starts))


def _run(controller: str, starts: float, t_step_min: int):
    fleet, profile, ref = _case(t_step_min)
    result = simulate_closed_loop(fleet, profile, ref, CONTROLLERS[controller](),
                                  forecaster=perfect(profile),
                                  compressor=_limits(fleet.size, starts))
    return fleet, profile, result


@pytest.mark.parametrize("t_step_min", [5, 10])
@pytest.mark.parametrize("starts", [1, 2, 3])
@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_no_export_starts_a_unit_more_often_than_its_maximum(controller, starts, t_step_min):
    fleet, profile, result = _run(controller, starts, t_step_min)
    text = _export(fleet, profile, result)
    assert starts_over_limit(text, t_step_min=t_step_min, max_starts_per_hour=starts) == []
    # the product's own count agrees
    summary = start_summary(result.hvac_on, _limits(fleet.size, starts), profile.t_step_h)
    assert summary["starts_over_limit"] == 0
    assert summary["max_starts_in_any_hour"] <= starts


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_without_a_limit_these_runs_start_more_often_so_the_check_bites(controller):
    fleet, profile, result = _run(controller, np.inf, 5)
    text = _export(fleet, profile, result)
    assert starts_over_limit(text, t_step_min=5, max_starts_per_hour=2)
    assert start_summary(result.hvac_on, _limits(fleet.size, 2), profile.t_step_h
                         )["starts_over_limit"] > 0


def test_the_spell_state_remembers_starts_for_sixty_minutes_and_blocks_the_next():
    limits = _limits(2, 2)
    spell = SpellState(np.array([False, False]), np.array([np.inf, np.inf]))
    d_h = 10 / 60
    # unit 0 starts at 0 and at 20 min; unit 1 never
    for on in ([1, 0], [0, 0], [1, 0], [0, 0]):
        spell = spell.advance(np.array(on, dtype=bool), d_h)
    assert spell.recent_starts().tolist() == [2, 0]
    state = CompressorState(limits, spell, d_h)
    assert state.start_blocked.tolist() == [True, False]
    assert state.locked_off.tolist() == [True, False] and not state.locked_on.any()
    # the envelope and greedy see it as must-OFF whatever the comfort says
    model = DiscreteThermalModel.for_fleet(make_fleet(2), d_h)
    hot = np.array([30.0, 30.0])
    free = unit_freedom(model, hot, np.full(2, 35.0), state.locked_on, state.locked_off)
    assert free.must_off.tolist() == [True, False]
    # 60 minutes after the first start it may start again
    spell = spell.advance(np.array([0, 0], dtype=bool), d_h)
    spell = spell.advance(np.array([0, 0], dtype=bool), d_h)
    assert spell.recent_starts().tolist() == [1, 0]
    assert not CompressorState(limits, spell, d_h).start_blocked.any()


def test_allowed_sequences_count_the_run_s_starts_and_their_own():
    d_h = 10 / 60
    spell = SpellState(np.array([False]), np.array([np.inf]),
                       np.array([[30.0]]))  # one start 30 min ago
    state = CompressorState(_limits(1, 2), spell, d_h)
    seqs = np.array([[1, 0, 1, 0, 0, 0],   # starts now and at 20 min: 3 within 60 min
                     [1, 0, 0, 1, 0, 0],   # now and at 30 min, when the old one is 60 ago
                     [1, 0, 1, 0, 1, 0],   # its own three starts within 40 min
                     [1, 1, 1, 1, 1, 1]])  # one start
    assert state.allowed_sequences(seqs).tolist() == [[False, True, False, True]]
    assert CompressorState(_limits(1, 3), spell, d_h).allowed_sequences(seqs).tolist() == [
        [True, True, True, True]]  # the old start is out of the window by the third


def test_the_carried_in_start_counts_and_the_window_counter_counts_the_last_hour():
    fleet = make_fleet(1)
    fleet = replace(fleet, hvac_on_initial=np.ones(1), spell_initial_minutes=np.array([15.0]))
    assert SpellState.initial(fleet).start_ages_minutes.tolist() == [[15.0]]
    on = np.array([[1, 0, 1, 0, 1, 0, 0, 0, 1]]).T
    counts = starts_in_hour(on, 10 / 60, np.array([0.0]))
    assert counts[:, 0].tolist() == [1, 0, 2, 0, 3, 0, 0, 0, 2]  # at 80 min: 40 and 80


def test_the_fleet_column_wins_over_the_organisation_default():
    fleet = make_fleet(3)
    fleet = replace(fleet, max_starts_per_hour=np.array([4.0, np.nan, np.nan]))
    lim = CompressorLimits.resolve(fleet, 0.0, 0.0, 2.0)
    assert lim.max_starts_per_hour.tolist() == [4.0, 2.0, 2.0] and lim.active
    assert np.isinf(CompressorLimits.resolve(fleet).max_starts_per_hour[1:]).all()
    for bad in (0.5, 61.0, float("inf")):
        with pytest.raises(InvalidParameterError):
            CompressorDefaults(max_starts_per_hour=bad)


def test_a_run_takes_the_organisations_maximum_and_says_so():
    fleet, profile, _ = _case(5)
    out = execute_run(fleet, profile, PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=11),
                      ControlSpec(controller="greedy"),
                      organisation_compressor=CompressorDefaults(max_starts_per_hour=2.0))
    comp = out.manifest["compressor"]
    assert comp["defaults"]["max_starts_per_hour"] == {"value": 2.0, "source": "organisation"}
    assert comp["buildings_with_start_limit"] == fleet.size
    assert comp["starts_over_limit"] == 0 and comp["max_starts_in_any_hour"] <= 2
    free = execute_run(fleet, profile, PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=11),
                       ControlSpec(controller="greedy"))
    assert free.manifest["compressor"]["defaults"]["max_starts_per_hour"]["source"] == "none"
    assert free.manifest["compressor"]["max_starts_in_any_hour"] > 2
