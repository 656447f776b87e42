"""The benchmark's yardsticks are right on small cases."""

import numpy as np
import pytest

from bench.bound import perfect_foresight_rmse_kw
from bench.naive import NaiveCvxpyController
from brute_force import assert_claims_hold, enumerate_step
from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.control import StepContext
from dpflex.core.controllers import ControlSpec
from dpflex.core.envelope import unit_freedom
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.mpc import MiqpController, MiqpSettings
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.scenarios.measured import measured_profile
from factories import make_fleet, perfect


def test_the_physical_limit_is_below_every_controller():
    mp = measured_profile(days=1, t_step_min=30, n_buildings=8, start="07-11")
    fleet = generate_fleet(8, seed=8)
    ref = release_reference_kw(PrivacySpec(epsilon=0.5, sensitivity_kw=3, seed=8),
                               mp.profile.pv_kw).reference_kw
    bound = perfect_foresight_rmse_kw(fleet, mp.profile, ref)
    for spec in (ControlSpec(controller="greedy"), ControlSpec(solve_time_limit_s=0.05)):
        r = simulate_closed_loop(fleet, mp.profile, ref, spec.build(),
                                 forecaster=perfect(mp.profile))
        assert bound <= float(np.sqrt(np.mean(r.tracking_error_kw**2))) + 1e-6


# a hot afternoon; a cool night where OFF units drift below the band (not charged)
@pytest.mark.parametrize(("t_out_c", "ghi_w_m2", "temps_c"), [
    (31.0, 700.0, (23.0, 23.2, 22.9)), (16.0, 0.0, (22.8, 23.4, 22.6))])
def test_the_naive_formulation_reaches_the_enumerated_optimum_on_a_tiny_step(
        t_out_c, ghi_w_m2, temps_c):
    fleet = make_fleet(3, seed=4)
    model = DiscreteThermalModel.for_fleet(fleet, 0.25)
    t_out, ghi = np.full(3, t_out_c), np.full(3, ghi_w_m2)
    drive = model.drive_c(t_out, ghi)
    temps = np.array(temps_c)
    ref = np.array([6.0, 11.0, 5.0])
    ctx = StepContext(0, temps, drive, ref, unit_freedom(model, temps, drive[0]))
    settings = MiqpSettings(horizon_steps=3, mip_gap=0.0, solve_time_limit_s=10)
    naive = NaiveCvxpyController(settings, time_limit_s=20)
    naive.reset(model)
    ours = MiqpController(settings)
    ours.reset(model)
    a, b = naive.decide(ctx), ours.decide(ctx)
    # the naive model lacks the applied-step band rule: its optimum is that of every plan
    every_plan = enumerate_step(fleet, temps, t_out, ghi, ref, settings, 0.25,
                                applied_step_rule=False)
    with_rule = enumerate_step(fleet, temps, t_out, ghi, ref, settings, 0.25)
    assert a.stats.objective == pytest.approx(every_plan.optimum, rel=1e-6)
    assert b.stats.objective == pytest.approx(with_rule.optimum, rel=1e-9)
    assert_claims_hold(with_rule, b.stats, tuple(b.hvac_on.astype(int).tolist()), 0.0)


def test_the_forecast_targets_pick_the_best_realistic_forecaster_and_judge_it():
    from bench.forecast_bench import targets

    def row(controller, forecast, rmse, viol=0.0):
        return {"controller": controller, "forecast": forecast, "rmse_all_kw": rmse,
                "control_caused_violation_degh_per_building_day": viol}

    rows = [row("miqp", "perfect", 100.0), row("miqp", "persistence", 112.0),
            row("miqp", "ml", 108.0, 0.06), row("greedy", "perfect", 120.0),
            row("greedy", "persistence", 111.0), row("greedy", "ml", 109.0)]
    t = targets(rows)
    assert t["best_realistic"] == "ml" and t["ranking_by_rmse_all"] == ["ml", "persistence"]
    assert t["rmse_all_vs_perfect"] == pytest.approx(1.08) and t["within_10pct_of_perfect"]
    assert t["no_worse_than_greedy"] and not t["violations_within_0_05"]
    rows[2]["rmse_all_kw"] = 111.5  # ml still best, but now worse than greedy with ml
    rows[1]["rmse_all_kw"] = 115.0
    t = targets(rows)
    assert t["best_realistic"] == "ml" and not t["no_worse_than_greedy"]
    assert not t["within_10pct_of_perfect"]


def test_the_compressor_section_reports_every_minimum_with_no_short_spell():
    from bench.compressor_bench import MINIMUMS_MIN, compressor_section

    doc = compressor_section(lambda what: None, steps=6)
    assert doc["inputs"]["steps"] == 6 and doc["inputs"]["buildings"] == 100
    runs = doc["runs"]
    assert {(r["controller"], r["min_on_off_minutes"]) for r in runs.values()} == {
        (c, m) for c in ("miqp", "greedy") for m in MINIMUMS_MIN}
    assert all(r["spells_shorter_than_minimum"] == 0 for r in runs.values())
    assert runs["miqp_0min"]["rmse_all_vs_no_minimum"] == 1.0


def test_the_easy_step_section_decides_far_references_at_the_edge_within_the_gap():
    from bench.easy_bench import easy_section

    doc = easy_section(lambda what: None, sizes=(100,), steps=2)["100"]
    gap = MiqpSettings().mip_gap
    for name in ("below", "above", "reachable"):
        runs = doc[name]
        assert runs["before"]["steps_edge_path"] == 0  # the path switched off
        assert runs["after"]["gap_max"] <= gap and runs["before"]["gap_max"] <= gap
        # after - optimum <= gap (after - offset) and before >= optimum: at most 1 / (1 - gap)
        assert runs["first_step_objective_after_over_before"] <= 1 / (1 - gap) + 1e-9
    assert doc["below"]["after"]["steps_edge_path"] >= 1
    assert doc["reachable"]["after"]["steps_edge_path"] == 0
