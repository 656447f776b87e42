"""Compressor protection: minimum on/off times are hard limits for every controller.

The closed-loop claims are checked on the buildings.csv export by
:func:`spell_check.short_spells`, written from the export format alone: no complete spell
(after the first of the run, before the last) is shorter than its unit's minimum, for
the MIQP controller (its default path, SCIP at a zero gap, and the decomposition path
without SCIP) and the greedy stack, at minimums of 0-30 min and steps of 5-15 min.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from brute_force import assert_claims_hold, enumerate_step
from dpflex.core.closed_loop import ClosedLoopResult, simulate_closed_loop
from dpflex.core.compressor import (
    CompressorLimits,
    CompressorState,
    SpellState,
    minimum_steps,
    spell_summary,
)
from dpflex.core.control import StepContext
from dpflex.core.controllers import ControlSpec
from dpflex.core.envelope import flexibility_envelope_kw, unit_freedom
from dpflex.core.errors import InvalidParameterError
from dpflex.core.fleet import Fleet
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.greedy import GreedyController
from dpflex.core.metrics import run_metrics
from dpflex.core.mpc import MiqpController, MiqpSettings
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.io.run_export import buildings_csv, iter_buildings_csv
from dpflex.scenarios.demo import demo_scenario
from dpflex.scenarios.measured import measured_profile
from dpflex.services.run_execution import execute_run
from factories import make_fleet, make_profile, perfect
from spell_check import short_spells, spells_by_building

GOLDEN = Path(__file__).parent.parent / "data" / "golden_decisions_no_limits.csv"
N_BUILDINGS = 6
STEPS = 24


def _window(profile: Profile, start: int, steps: int) -> Profile:
    sl = slice(start, start + steps)
    return Profile(profile.timestamp[sl], profile.pv_kw[sl], profile.temp_outdoor_c[sl],
                   profile.ghi_w_m2[sl], profile.t_step_h)


def _case(t_step_min: int) -> tuple[Fleet, Profile, np.ndarray]:
    """Measured July midday (PV and heat), a small fleet, a noisy (seeded) reference."""
    mp = measured_profile(days=1, t_step_min=t_step_min, n_buildings=N_BUILDINGS,
                          start="07-11")
    start = (10 * 60) // t_step_min  # 10:00
    profile = _window(mp.profile, start, STEPS)
    fleet = generate_fleet(N_BUILDINGS, seed=7)
    ref = release_reference_kw(PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=11),
                               profile.pv_kw).reference_kw
    return fleet, profile, ref


def _export(fleet: Fleet, profile: Profile, result: ClosedLoopResult) -> str:
    stamps = [t.isoformat() for t in profile.timestamp]
    return "".join(iter_buildings_csv(stamps, fleet.building_id, result.hvac_on,
                                      result.temp_indoor_c))


CONTROLLERS = {
    "miqp": lambda: MiqpController(MiqpSettings()),
    "miqp_scip_gap0": lambda: MiqpController(MiqpSettings(mip_gap=0.0)),
    "miqp_decomposition": lambda: MiqpController(MiqpSettings(scip_max_buildings=0)),
    "greedy": GreedyController,
}


def _run(controller: str, minimum_min: float, t_step_min: int
         ) -> tuple[Fleet, Profile, ClosedLoopResult]:
    fleet, profile, ref = _case(t_step_min)
    limits = CompressorLimits(np.full(fleet.size, minimum_min), np.full(fleet.size, minimum_min))
    result = simulate_closed_loop(fleet, profile, ref, CONTROLLERS[controller](),
                                  forecaster=perfect(profile), compressor=limits)
    return fleet, profile, result


@pytest.mark.parametrize("t_step_min", [5, 10, 15])
@pytest.mark.parametrize("minimum_min", [0, 10, 20, 30])
@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_no_exported_spell_is_shorter_than_its_minimum(controller, minimum_min, t_step_min):
    fleet, profile, result = _run(controller, minimum_min, t_step_min)
    text = _export(fleet, profile, result)
    assert short_spells(text, t_step_min=t_step_min, min_on_minutes=minimum_min,
                        min_off_minutes=minimum_min) == []
    # the product's own count agrees
    assert run_metrics(fleet, profile, result).spells_shorter_than_minimum == 0
    if controller == "miqp_scip_gap0":
        assert any(s.extra["scip_ran"] for s in result.step_stats), "SCIP never ran"
    if controller == "miqp_decomposition":
        assert not any(s.extra["scip_ran"] for s in result.step_stats)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_without_limits_these_runs_do_switch_faster_than_the_minimums(controller):
    # the checker can fail on these cases: with no limits every controller leaves spells
    # of one 10-min step, shorter than 20 min
    fleet, profile, result = _run(controller, 0, 10)
    complete = [s for spells in spells_by_building(_export(fleet, profile, result)).values()
                for s in spells[1:-1]]
    assert len(complete) > 20
    assert short_spells(_export(fleet, profile, result), t_step_min=10, min_on_minutes=20,
                        min_off_minutes=20)


def test_a_minimum_that_is_not_a_multiple_of_the_step_rounds_up():
    assert minimum_steps([15.0, 20.0, 0.0, 10.0, 1.0], 1 / 6).tolist() == [2, 2, 0, 1, 1]
    fleet, profile, result = _run("miqp", 15, 10)
    spells = [s for sp in spells_by_building(_export(fleet, profile, result)).values()
              for s in sp[1:-1]]
    assert min(length for _, length, _ in spells) == 2  # 20 min: one step (10) is too short


def test_per_building_minimums_from_the_fleet_override_the_organisation_default():
    fleet, profile, ref = _case(10)
    fleet = replace(fleet, min_on_minutes=np.array([40.0, np.nan, 0, np.nan, 10, np.nan]),
                    min_off_minutes=np.array([np.nan, 30.0, 0, np.nan, 10, np.nan]))
    output = execute_run(fleet, profile, PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=11),
                         ControlSpec(min_on_minutes_default=20.0, min_off_minutes_default=20.0))
    ids = fleet.building_id
    want_on = dict(zip(ids, [40.0, 20.0, 0.0, 20.0, 10.0, 20.0], strict=True))
    want_off = dict(zip(ids, [20.0, 30.0, 0.0, 20.0, 10.0, 20.0], strict=True))
    text = buildings_csv(output)
    assert short_spells(text, t_step_min=10, min_on_minutes=want_on,
                        min_off_minutes=want_off) == []
    np.testing.assert_array_equal(output.result.limits.min_on_minutes, list(want_on.values()))
    assert output.metrics.spells_shorter_than_minimum == 0
    assert output.manifest["compressor"]["min_on_minutes_max"] == 40.0
    assert output.manifest["compressor"]["buildings_from_fleet"] == 4
    assert output.manifest["metrics"]["starts_per_unit_per_day_mean"] > 0


def test_the_spell_carried_into_the_run_is_honoured():
    # every unit is ON, 0 / 25 / 30 min into its spell, minimum on 30 min, 10-min steps;
    # the reference is 0 and the weather cool, so every unit would switch OFF at once
    fleet = replace(make_fleet(3, temp_initial_c=23.0),
                    hvac_on_initial=np.ones(3), spell_initial_minutes=np.array([0.0, 25, 30]))
    profile = make_profile(np.full(6, 24.0), np.zeros(6), 1 / 6)
    limits = CompressorLimits(np.full(3, 30.0), np.zeros(3))
    for make in (GreedyController, lambda: MiqpController(MiqpSettings(horizon_steps=4))):
        result = simulate_closed_loop(fleet, profile, np.zeros(6), make(),
                                      forecaster=perfect(profile), compressor=limits)
        on = result.hvac_on.T.tolist()
        assert on[0][:3] == [1, 1, 1]  # locked for 3 steps (30 min)
        assert on[1][:1] == [1]  # 25 min in: locked for one more step
        assert on[2][0] == 0  # 30 min in: free at once
        assert on[1][1] == 0 and on[0][3] == 0  # off once free
        assert result.hvac_locked[:, 0].tolist()[:4] == [1, 1, 1, 0]
        initial = {b: (True, m) for b, m in zip(fleet.building_id, [0.0, 25.0, 30.0],
                                                strict=True)}
        assert short_spells(_export(fleet, profile, result), t_step_min=10,
                            min_on_minutes=30, min_off_minutes=0, initial=initial) == []


def test_the_checker_judges_the_carried_in_spell_when_it_is_known():
    text = ("timestamp,step,building_id,hvac_on,temp_indoor_c\n"
            "t0,0,a,1,23\nt1,1,a,0,23\nt2,2,a,0,23\n")
    assert short_spells(text, t_step_min=10, min_on_minutes=30, min_off_minutes=0) == []
    found = short_spells(text, t_step_min=10, min_on_minutes=30, min_off_minutes=0,
                         initial={"a": (True, 15.0)})
    assert [(s.building_id, s.on, s.steps) for s in found] == [("a", True, 1)]
    assert short_spells(text, t_step_min=10, min_on_minutes=30, min_off_minutes=0,
                        initial={"a": (True, 20.0)}) == []


# --- the envelope -------------------------------------------------------------------------


def test_locked_units_join_the_must_sets_and_the_lock_wins_over_comfort():
    fleet = make_fleet(4, seed=0)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    drive = model.drive_c(30.0, 600.0)
    # hot (comfort must-ON), cold (comfort must-OFF), two in the middle (free)
    temps = np.array([23.49, 22.55, 23.0, 23.0])
    plain = unit_freedom(model, temps, drive)
    assert plain.must_on.tolist() == [True, False, False, False]
    assert plain.must_off.tolist() == [False, True, False, False]
    # the hot unit locked OFF, the cold one locked ON, one middle unit locked ON
    lock_on = np.array([False, True, True, False])
    lock_off = np.array([True, False, False, False])
    f = unit_freedom(model, temps, drive, lock_on, lock_off)
    assert f.must_on.tolist() == [False, True, True, False]
    assert f.must_off.tolist() == [True, False, False, False]
    assert f.free.tolist() == [False, False, False, True]
    lo, hi = flexibility_envelope_kw(model, temps, drive, lock_on, lock_off)
    p = fleet.hvac_power_kw
    assert lo == pytest.approx(p[1] + p[2])
    assert hi == pytest.approx(p[1] + p[2] + p[3])


def test_the_closed_loop_envelope_holds_the_locked_units():
    fleet, profile, result = _run("miqp", 30, 10)
    model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    locked = result.hvac_locked > 0
    assert locked.any()
    for k in range(result.steps):
        on = result.hvac_on[k] > 0
        lo, hi = flexibility_envelope_kw(model, result.temp_indoor_c[k], drive[k],
                                         locked[k] & on, locked[k] & ~on)
        assert (result.envelope_min_kw[k], result.envelope_max_kw[k]) == (lo, hi)
        # a locked unit's power is in the envelope's floor (ON) or outside its ceiling (OFF)
        assert result.envelope_min_kw[k] >= fleet.hvac_power_kw[locked[k] & on].sum() - 1e-9


def test_a_unit_locked_off_while_too_hot_stays_off_and_the_violation_is_the_locks():
    # one unit just switched OFF (minimum off 30 min), hot and heating up fast
    fleet = replace(make_fleet(1, temp_initial_c=23.45), hvac_on_initial=np.zeros(1),
                    spell_initial_minutes=np.zeros(1))
    profile = make_profile(np.full(4, 36.0), np.full(4, 900.0), 1 / 6)
    limits = CompressorLimits(np.zeros(1), np.full(1, 30.0))
    for make in (GreedyController, lambda: MiqpController(MiqpSettings(horizon_steps=4))):
        result = simulate_closed_loop(fleet, profile, np.full(4, 10.0), make(),
                                      forecaster=perfect(profile), compressor=limits)
        assert result.hvac_on[:3, 0].tolist() == [0, 0, 0]
        m = run_metrics(fleet, profile, result)
        assert m.above_band_after_off_degh > 0
        assert m.lock_caused_violation_degh > 0
        assert m.avoidable_violation_degh == 0  # the lock forbade the other choice
        assert m.control_caused_violation_degh == pytest.approx(
            m.avoidable_violation_degh + m.control_caused_not_avoidable_degh
            + m.lock_caused_violation_degh)


# --- brute force with locks ------------------------------------------------------------------


def _locked_step(seed: int, n: int, settings: MiqpSettings, t_step_h: float = 0.25):
    rng = np.random.default_rng(seed)
    fleet = make_fleet(n, seed=seed)
    temp0 = rng.uniform(22.5, 23.5, n)
    horizon = settings.horizon_steps
    t_out, ghi = rng.uniform(24, 34, horizon), rng.uniform(0, 900, horizon)
    ref = rng.uniform(0, n * 5.6, horizon)
    limits = CompressorLimits(rng.choice([0.0, 15.0, 30.0, 45.0], n),
                              rng.choice([0.0, 15.0, 30.0, 45.0], n))
    spell = SpellState(rng.uniform(size=n) < 0.5, rng.choice([0.0, 15.0, 30.0], n))
    state = CompressorState(limits, spell, t_step_h)
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    drive = model.drive_c(t_out, ghi)
    ctrl = MiqpController(settings)
    ctrl.reset(model)
    freedom = unit_freedom(model, temp0, drive[0], state.locked_on, state.locked_off)
    decision = ctrl.decide(StepContext(0, temp0, drive, ref, freedom, compressor=state))
    truth = enumerate_step(fleet, temp0, t_out, ghi, ref, settings, t_step_h,
                           spell=(spell.hvac_on, spell.minutes, limits.min_on_minutes,
                                  limits.min_off_minutes))
    return truth, decision, state


LOCK_SETTINGS = MiqpSettings(horizon_steps=3, mip_gap=0.0)
LOCK_INSTANCES = [(seed, n) for n in (3, 4) for seed in range(12)]


@pytest.mark.parametrize(("seed", "n"), LOCK_INSTANCES)
@pytest.mark.parametrize("scip", [True, False])
def test_with_locks_the_step_is_optimal_over_the_allowed_plans_and_keeps_the_locks(seed, n,
                                                                                   scip):
    settings = LOCK_SETTINGS if scip else replace(LOCK_SETTINGS, scip_max_buildings=0)
    truth, decision, state = _locked_step(seed, n, settings)
    first = tuple(decision.hvac_on.astype(int).tolist())
    assert_claims_hold(truth, decision.stats, first, settings.mip_gap)
    held = state.locked
    assert (decision.hvac_on[held] == state.spell.hvac_on[held]).all()


def test_the_locked_instances_include_locks_that_change_the_optimum():
    # the brute force with locks differs from the one without on some instances (else the
    # test above would not tell a solver that ignores locks)
    changed = 0
    for seed, n in LOCK_INSTANCES:
        truth, _, state = _locked_step(seed, n, LOCK_SETTINGS)
        rng = np.random.default_rng(seed)
        fleet = make_fleet(n, seed=seed)
        temp0 = rng.uniform(22.5, 23.5, n)
        t_out, ghi = rng.uniform(24, 34, 3), rng.uniform(0, 900, 3)
        ref = rng.uniform(0, n * 5.6, 3)
        free = enumerate_step(fleet, temp0, t_out, ghi, ref, LOCK_SETTINGS, 0.25)
        changed += truth.optimum > free.optimum + 1e-9
        assert state.locked.any() or truth.optimum == pytest.approx(free.optimum)
    assert changed >= 5


# --- no limits: exactly the decisions of a controller without compressor protection --------


def _golden() -> dict[str, np.ndarray]:
    rows: dict[str, list[list[int]]] = {}
    for line in GOLDEN.read_text().splitlines()[1:]:
        controller, _, bits = line.split(",")
        rows.setdefault(controller, []).append([int(b) for b in bits])
    return {c: np.array(v) for c, v in rows.items()}


@pytest.mark.parametrize("controller", ["miqp", "greedy"])
def test_zero_minimums_give_the_recorded_decisions_on_the_demo_case(controller):
    demo = demo_scenario()
    fleet, profile = demo.fleet, _window(demo.profile, 60, 12)
    full = release_reference_kw(PrivacySpec(epsilon=demo.epsilon,
                                            sensitivity_kw=demo.sensitivity_kw, seed=20180),
                                demo.profile.pv_kw).reference_kw
    zero = CompressorLimits(np.zeros(fleet.size), np.zeros(fleet.size))
    result = simulate_closed_loop(fleet, profile, full[60:72],
                                  ControlSpec(controller=controller).build(),
                                  forecaster=perfect(profile), compressor=zero)
    np.testing.assert_array_equal(result.hvac_on, _golden()[controller])
    assert not result.hvac_locked.any()


# --- the spell record ----------------------------------------------------------------------


def test_the_spell_state_advances_and_locks_by_minutes():
    spell = SpellState(np.array([True, False, True]), np.array([5.0, 0.0, np.inf]))
    limits = CompressorLimits(np.array([15.0, 20.0, 15.0]), np.array([0.0, 20.0, 20.0]))
    state = CompressorState(limits, spell, 1 / 6)
    assert state.locked.tolist() == [True, True, False]
    after = spell.advance(np.array([True, True, False]), 1 / 6)
    assert after.hvac_on.tolist() == [True, True, False]
    assert after.minutes.tolist() == [15.0, 10.0, 10.0]
    assert CompressorState(limits, after, 1 / 6).locked.tolist() == [False, True, True]


def test_allowed_sequences_judge_every_spell_that_ends_in_the_horizon():
    seqs = np.array([[1, 1, 1], [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1], [0, 1, 0]], float)
    # ON for 10 min, minimum on 20 / off 20 min, 10-min steps
    state = CompressorState(CompressorLimits(np.array([20.0]), np.array([20.0])),
                            SpellState(np.array([True]), np.array([10.0])), 1 / 6)
    assert state.allowed_sequences(seqs)[0].tolist() == [True, False, True, True, False,
                                                         False]


def test_spell_summary_leaves_out_the_first_and_last_spell():
    u = np.array([[1], [1], [0], [1], [1], [1], [0]])  # first ON (2), OFF 1, ON 3, last OFF
    s = spell_summary(u, 1 / 6, CompressorLimits(np.array([20.0]), np.array([20.0])))
    assert s.spell_shortest_off_minutes == 10.0 and s.spell_longest_on_minutes == 30.0
    assert s.spells_shorter_than_minimum == 1
    assert s.starts_per_unit_per_day_mean == pytest.approx(1 / (7 / 144))


def test_the_organisation_defaults_are_range_checked():
    for bad in (-1.0, 241.0, float("nan"), True):
        with pytest.raises(InvalidParameterError) as info:
            ControlSpec(min_on_minutes_default=bad)
        assert info.value.parameter == "min_on_minutes_default"
    assert ControlSpec(min_off_minutes_default=240).min_off_minutes_default == 240


def test_chunked_subproblems_see_the_same_allowed_sequences():
    from concurrent.futures import ThreadPoolExecutor

    from dpflex.core.mpc import build_choice_problem

    fleet = make_fleet(7, seed=3)
    model = DiscreteThermalModel.for_fleet(fleet, 1 / 6)
    rng = np.random.default_rng(3)
    temp0 = rng.uniform(22.6, 23.4, 7)
    drive = model.drive_c(np.full(6, 31.0), np.full(6, 700.0))
    state = CompressorState(CompressorLimits(np.full(7, 30.0), np.full(7, 20.0)),
                            SpellState(rng.uniform(size=7) < 0.5, rng.choice([0.0, 10, 40], 7)),
                            1 / 6)
    ctx = StepContext(0, temp0, drive, np.full(6, 15.0),
                      unit_freedom(model, temp0, drive[0], state.locked_on, state.locked_off),
                      compressor=state)
    whole = build_choice_problem(model, ctx, MiqpSettings())
    with ThreadPoolExecutor(2) as pool:
        chunked = build_choice_problem(model, ctx, MiqpSettings(), pool, chunk_buildings=3)
    np.testing.assert_array_equal(whole.cost, chunked.cost)
    assert np.isinf(whole.cost).sum() > np.isinf(build_choice_problem(
        model, replace(ctx, compressor=None), MiqpSettings()).cost).sum()
