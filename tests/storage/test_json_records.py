"""The codecs of the JSON columns: what the current code writes round-trips exactly, every
older shape decodes, and the defaults are defined once."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from dpflex.core.controllers import ControlSpec
from dpflex.core.privacy import DailyTargetRequest, PrivacySpec, privacy_accounting, spec_record
from dpflex.storage.records import (
    ACCOUNTING,
    CONTROL,
    DEFAULT_MECHANISM,
    FORECAST_BEFORE_FORECASTERS,
    LIVE_KEY,
    METRICS,
    PRIVACY,
    StoredMetrics,
    StoredPrivacy,
)

BACKEND = Path(__file__).resolve().parents[2] / "backend" / "dpflex"
LOCATION = (39.74, -105.18)

SPECS = [
    PrivacySpec(epsilon=0.5, sensitivity_kw=3.0),
    PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7),
    PrivacySpec(mechanism="gaussian", epsilon=0.5, sensitivity_kw=3.0, delta=1e-6),
    DailyTargetRequest(epsilon_per_day=10.0, delta=1e-6, sensitivity_kw=1.0).calibrate(144),
]


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("location", [None, LOCATION])
def test_the_privacy_record_of_a_spec_round_trips_exactly(spec, location):
    stored = PRIVACY.encode(StoredPrivacy.of(spec, location))
    # the keys and values the run and live session rows have always been written with
    assert stored == {**spec_record(spec), "location": None if location is None else {
        "latitude": location[0], "longitude": location[1]}}
    assert list(stored) == [*spec_record(spec), "location"]
    decoded = PRIVACY.decode(stored)
    assert PRIVACY.encode(decoded) == stored
    assert decoded.spec() == spec
    assert decoded.location == location
    assert decoded.drawn_scale_kw() == spec.scale_kw
    assert decoded.is_seeded is spec.seeded


def test_an_empty_privacy_record_decodes_to_the_documented_defaults():
    assert PRIVACY.decode({}) == StoredPrivacy()
    assert StoredPrivacy().mechanism == DEFAULT_MECHANISM == PrivacySpec(
        epsilon=1.0, sensitivity_kw=1.0).mechanism == "laplace"
    with pytest.raises(ValueError, match="epsilon and sensitivity_kw"):
        StoredPrivacy().spec()


def test_older_privacy_records_decode():
    # before the Gaussian mechanism, scale_kw, seeded, location and calibration
    oldest = PRIVACY.decode({"epsilon": 0.5, "sensitivity_kw": 3.0, "seed": 7})
    assert oldest.mechanism == "laplace" and oldest.location is None
    assert oldest.daily_target is None and oldest.is_seeded
    assert oldest.drawn_scale_kw() == pytest.approx(6.0)  # recomputed: b = Delta Q / epsilon
    assert oldest.spec() == PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7)
    gaussian = PRIVACY.decode({"mechanism": "gaussian", "epsilon": 0.5, "sensitivity_kw": 3.0,
                               "delta": 1e-6})
    assert gaussian.drawn_scale_kw() == PrivacySpec(
        mechanism="gaussian", epsilon=0.5, sensitivity_kw=3.0, delta=1e-6).scale_kw
    # early records carried the public steps, as a list or as an object holding one
    assert PRIVACY.decode({"public_steps": [3, 1]}).public_steps == (3, 1)
    assert PRIVACY.decode({"public_steps": {"steps": [2], "n": 1}}).public_steps == (2,)
    assert PRIVACY.decode({"public_steps": None}).public_steps is None
    assert PRIVACY.encode(PRIVACY.decode({"public_steps": [3, 1]}))["public_steps"] == [3, 1]
    assert "public_steps" not in PRIVACY.encode(StoredPrivacy())


def test_the_laplace_default_of_a_stored_record_is_written_once():
    """Only the spec defines the default mechanism; no module of the backend spells out a
    fallback of ``"mechanism"`` itself (``.get("mechanism", "laplace")``)."""
    fallbacks = []
    for path in BACKEND.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "get" and len(node.args) == 2
                    and isinstance(node.args[0], ast.Constant)
                    and node.args[0].value == "mechanism"):
                fallbacks.append(f"{path.relative_to(BACKEND)}:{node.lineno}")
    assert fallbacks == []


@pytest.mark.parametrize("spec", [ControlSpec(), ControlSpec(controller="greedy",
                                                              forecast="persistence",
                                                              horizon_steps=4, deadline_s=2.0)])
def test_the_control_record_round_trips_exactly(spec):
    stored = CONTROL.encode(spec)
    assert stored == spec.as_dict()
    assert CONTROL.decode(stored) == spec
    assert CONTROL.encode(CONTROL.decode(stored)) == stored


def test_older_control_records_decode_with_the_control_defaults():
    # before forecasters a run planned on perfect forecasts; the rest are the defaults
    assert CONTROL.decode({}) == ControlSpec(forecast=FORECAST_BEFORE_FORECASTERS)
    assert FORECAST_BEFORE_FORECASTERS == "perfect" != ControlSpec().forecast
    # before compressor defaults and deadlines (and with a setting since removed)
    old = CONTROL.decode({"controller": "greedy", "horizon_steps": 6, "forecast": "auto",
                          "retired_knob": 1})
    assert old == ControlSpec(controller="greedy", horizon_steps=6, forecast="auto")


def test_the_accounting_record_round_trips_and_older_ones_decode():
    spec = SPECS[0]
    accounting = privacy_accounting(spec, 144, 1 / 6)
    stored = ACCOUNTING.encode(accounting)
    assert stored == accounting.as_dict()
    assert ACCOUNTING.decode(stored) == accounting
    # before protection, the guarantee, public steps and calibration were recorded
    first = ("epsilon_per_step", "epsilon_per_hour", "epsilon_per_day", "epsilon_run_pure",
             "epsilon_run_approx", "delta_run_approx", "delta_per_step", "steps",
             "steps_per_hour", "steps_per_day", "method", "rho_per_step", "rho_run")
    old = ACCOUNTING.decode({k: stored[k] for k in first})
    assert old.epsilon_per_step == accounting.epsilon_per_step
    assert (old.protection, old.guarantee, old.public_steps, old.daily_target) == (
        "", None, 0, None)


def test_the_metrics_column_holds_the_metrics_or_the_live_tracking():
    summary = {"steps": 24, "rmse_all_kw": 1.5}
    live = {"steps_done": 2, "timestamp": ["a", "b"], "run_end": "x",
            "reference_kw": [1.0, None], "fleet_power_kw": [0.5, 0.5], "pv_kw": [2.0, 2.0]}
    assert METRICS.decode(None) == StoredMetrics()
    assert METRICS.encode(StoredMetrics()) is None
    finished = METRICS.decode(summary)
    assert finished == StoredMetrics(summary=summary) and finished.live is None
    assert finished.rmse_all_kw == 1.5
    assert METRICS.encode(finished) == summary
    running = METRICS.decode({LIVE_KEY: live})
    assert running == StoredMetrics(live=live)
    assert running.summary is None and running.rmse_all_kw is None
    assert METRICS.encode(running) == {"live": live}
    with pytest.raises(ValueError, match="metrics or its live tracking"):
        StoredMetrics(summary=summary, live=live)
