from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import InvalidParameterError, RunCancelledError
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.greedy import GreedyController
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.scenarios.measured import measured_profile
from factories import make_fleet, make_profile, perfect

GOLDEN = Path(__file__).parent.parent / "data" / "golden_greedy_timeseries.csv"


def _golden_run():
    """Seeded greedy closed loop on measured data: 10 buildings, 15-min steps, one day."""
    mp = measured_profile(days=1, t_step_min=15, n_buildings=10, start="07-11")
    fleet = generate_fleet(10, seed=42)
    release = release_reference_kw(PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=42),
                                   mp.profile.pv_kw)
    result = simulate_closed_loop(fleet, mp.profile, release.reference_kw, GreedyController(),
                                  forecaster=perfect(mp.profile))
    return pd.DataFrame({
        "step": np.arange(result.steps),
        "reference_kw": result.reference_kw,
        "fleet_power_kw": result.fleet_power_kw,
        "envelope_min_kw": result.envelope_min_kw,
        "envelope_max_kw": result.envelope_max_kw,
        "units_on": result.hvac_on.sum(axis=1),
        "temp_mean_c": result.temp_indoor_c[:-1].mean(axis=1),
    })


def test_greedy_closed_loop_matches_the_golden_csv():
    got = _golden_run()
    want = pd.read_csv(GOLDEN)
    assert list(got.columns) == list(want.columns)
    np.testing.assert_allclose(got.to_numpy(float), want.to_numpy(float), rtol=0, atol=1e-9)


def test_progress_is_reported_after_every_step():
    fleet = make_fleet(4)
    profile = make_profile(np.full(5, 30.0), np.full(5, 600.0), 0.25)
    seen = []
    simulate_closed_loop(fleet, profile, np.full(5, 10.0), GreedyController(),
                         forecaster=perfect(profile), progress=lambda k, n: seen.append((k, n)))
    assert seen == [(1, 5), (2, 5), (3, 5), (4, 5), (5, 5)]


def test_each_finished_step_is_observed_before_its_progress_with_what_it_did():
    fleet = make_fleet(4)
    profile = make_profile(np.full(5, 30.0), np.full(5, 600.0), 0.25)
    reference = np.array([10.0, 0.0, 25.0, 5.0, 12.0])
    events: list[tuple[str, object]] = []
    result = simulate_closed_loop(
        fleet, profile, reference, GreedyController(), forecaster=perfect(profile),
        progress=lambda k, n: events.append(("progress", k)),
        on_step=lambda record: events.append(("step", record)))
    assert [kind for kind, _ in events] == ["step", "progress"] * 5
    records = [r for kind, r in events if kind == "step"]
    assert [r.step for r in records] == [0, 1, 2, 3, 4]
    np.testing.assert_allclose([r.reference_kw for r in records], reference)
    np.testing.assert_allclose([r.fleet_power_kw for r in records], result.fleet_power_kw)
    np.testing.assert_allclose([r.pv_kw for r in records], profile.pv_kw)


def test_cancel_is_checked_between_steps():
    fleet = make_fleet(4)
    profile = make_profile(np.full(6, 30.0), np.full(6, 600.0), 0.25)
    steps = []
    with pytest.raises(RunCancelledError, match="before step 3 of 6"):
        simulate_closed_loop(
            fleet, profile, np.full(6, 10.0), ControlSpec(solve_time_limit_s=0.05).build(),
            forecaster=perfect(profile), progress=lambda k, n: steps.append(k),
            should_cancel=lambda: len(steps) >= 3,
        )
    assert steps == [1, 2, 3]


def test_it_rejects_a_reference_of_the_wrong_length_or_non_finite():
    fleet = make_fleet(2)
    profile = make_profile(np.full(4, 30.0), np.full(4, 600.0), 0.25)
    with pytest.raises(InvalidParameterError, match="reference_kw"):
        simulate_closed_loop(fleet, profile, np.zeros(3), GreedyController(),
                             forecaster=perfect(profile))
    with pytest.raises(InvalidParameterError, match="reference_kw"):
        simulate_closed_loop(fleet, profile, np.array([0, np.nan, 0, 0]), GreedyController(),
                             forecaster=perfect(profile))


if __name__ == "__main__":  # PYTHONPATH=tests python tests/core/test_closed_loop.py rewrites it
    _golden_run().to_csv(GOLDEN, index=False, float_format="%.12g")
