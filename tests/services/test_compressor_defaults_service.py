"""A run's compressor defaults (docs/model.md, Compressor protection): a fleet row wins,
then the run's control, then the organisation's default, else no limit; the manifest
records which applied, and the exports keep the limit that applied."""

from __future__ import annotations

import numpy as np
import pytest

from dpflex.core.compressor import (
    CompressorDefaults,
    CompressorLimits,
    resolve_default,
    spell_summary,
)
from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import InvalidParameterError
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.privacy import PrivacySpec
from dpflex.scenarios.measured import measured_profile
from dpflex.services.run_execution import execute_run


def test_the_run_value_wins_then_the_organisations_else_no_limit():
    assert resolve_default(10.0, 30.0).record() == {"value": 10.0, "source": "run control"}
    assert resolve_default(0.0, 30.0).record() == {"value": 0.0, "source": "run control"}
    assert resolve_default(None, 30.0).record() == {"value": 30.0, "source": "organisation"}
    assert resolve_default(None, None).record() == {"value": 0.0, "source": "none"}


@pytest.mark.parametrize("bad", [{"min_on_minutes": -1.0}, {"min_off_minutes": 241.0},
                                 {"min_on_minutes": float("nan")}, {"min_on_minutes": True},
                                 {"max_starts_per_hour": 0.0},
                                 {"max_starts_per_hour": 61.0}])
def test_the_organisation_defaults_are_range_checked(bad):
    with pytest.raises(InvalidParameterError) as info:
        CompressorDefaults(**bad)
    assert info.value.parameter == next(iter(bad))


def test_a_run_without_its_own_value_keeps_the_organisations_minimum_in_every_spell():
    profile = measured_profile(weather_site="greensboro", start="07-01", days=1,
                               t_step_min=10, n_buildings=6).profile
    fleet = generate_fleet(6, seed=4)
    privacy = PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=2)
    org = CompressorDefaults(min_on_minutes=30.0, min_off_minutes=20.0)
    out = execute_run(fleet, profile, privacy, ControlSpec(controller="greedy"),
                      organisation_compressor=org)
    assert out.manifest["compressor"]["defaults"] == {
        "min_on_minutes": {"value": 30.0, "source": "organisation"},
        "min_off_minutes": {"value": 20.0, "source": "organisation"},
        "max_starts_per_hour": {"value": None, "source": "none"}}
    hvac = np.asarray(out.result.hvac_on)
    limits = out.manifest["compressor"]
    assert limits["min_on_steps_max"] == 3 and limits["min_off_steps_max"] == 2
    judged = spell_summary(hvac, profile.t_step_h, CompressorLimits.resolve(fleet, 30.0, 20.0))
    assert judged.spells_shorter_than_minimum == 0
    # without the organisation's default the same run short-cycles (so the check bites)
    free = execute_run(fleet, profile, privacy, ControlSpec(controller="greedy"))
    assert free.manifest["compressor"]["defaults"]["min_on_minutes"]["source"] == "none"
    assert spell_summary(np.asarray(free.result.hvac_on), profile.t_step_h,
                         CompressorLimits.resolve(fleet, 30.0, 20.0)
                         ).spells_shorter_than_minimum > 0
