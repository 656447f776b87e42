"""Physical ranges of fleets and profiles (docs/formats.md): every bound, just inside accepted and
just outside refused, naming the row and the column; values of 1e307 and 1e308; the demo and
every measured scenario pass."""

from __future__ import annotations

import math
from datetime import datetime, timedelta

import numpy as np
import pytest

from dpflex.core.errors import InvalidFleetError, InvalidProfileError
from dpflex.core.fleet import FLEET_COLUMNS
from dpflex.core.physical_ranges import FLEET_RANGES, PROFILE_RANGES, PhysicalRange
from dpflex.io.fleet_csv import fleet_to_csv, read_fleet_csv
from dpflex.io.profile_csv import profile_to_csv, read_profile_csv
from dpflex.scenarios.demo import demo_scenario
from dpflex.scenarios.measured import PV_SOURCES, measured_profile, sites

FLEET_BASE = {
    "building_id": "b1", "thermal_resistance_c_per_kw": 2.0,
    "thermal_capacitance_kwh_per_c": 10.0, "hvac_power_kw": 5.6, "cop": 2.5,
    "solar_aperture_m2": 3.0, "internal_gain_kw": 1.0, "temp_min_c": 0.0,
    "temp_max_c": 50.0, "temp_setpoint_c": 25.0, "temp_initial_c": 23.1,
}  # fmt: skip
PROFILE_COLUMNS = ("timestamp", "pv_kw", "temp_outdoor_c", "ghi_w_m2", "base_load_kw")
PROFILE_BASE = {"pv_kw": 1.5, "temp_outdoor_c": 25.0, "ghi_w_m2": 100.0, "base_load_kw": 0.5}


def _edges(allowed: PhysicalRange) -> list[tuple[float, bool]]:
    """(value, accepted) just inside and just outside each bound."""
    low_in = np.nextafter(allowed.low, math.inf) if allowed.low_open else allowed.low
    low_out = allowed.low if allowed.low_open else np.nextafter(allowed.low, -math.inf)
    return [(float(low_in), True), (float(low_out), False),
            (allowed.high, True), (float(np.nextafter(allowed.high, math.inf)), False)]  # fmt: skip


def _cases(ranges: dict[str, PhysicalRange]) -> list:
    return [pytest.param(col, value, ok, id=f"{col}={value!r}-{'in' if ok else 'out'}")
            for col, allowed in ranges.items() for value, ok in _edges(allowed)]  # fmt: skip


def _fleet_text(row: dict[str, object]) -> bytes:
    cells = [row[c] if isinstance(row[c], str) else repr(row[c]) for c in FLEET_COLUMNS]
    good = dict(FLEET_BASE, building_id="b0")
    first = [good[c] if isinstance(good[c], str) else repr(good[c]) for c in FLEET_COLUMNS]
    return ("\n".join([",".join(FLEET_COLUMNS), ",".join(first), ",".join(cells)]) + "\n").encode()


@pytest.mark.parametrize(("column", "value", "accepted"), _cases(FLEET_RANGES))
def test_every_fleet_bound_is_enforced_where_it_is_stated(column, value, accepted) -> None:
    # temp_min_c < temp_max_c: the band's own rule keeps min just below 50 and max above 0
    if accepted and column == "temp_min_c" and value == FLEET_RANGES[column].high:
        value = float(np.nextafter(value, -math.inf))
    if accepted and column == "temp_max_c" and value == FLEET_RANGES[column].low:
        value = float(np.nextafter(value, math.inf))
    row = dict(FLEET_BASE, **{column: value})
    if column == "temp_min_c":  # keep the band coherent: min <= setpoint <= max
        row["temp_setpoint_c"] = max(value, 25.0) if math.isfinite(value) else 25.0
    if column == "temp_max_c":
        row["temp_setpoint_c"] = min(value, 25.0)
    text = _fleet_text(row)
    if accepted:
        fleet = read_fleet_csv(text, file_name="f.csv")
        assert getattr(fleet, column)[1] == value
        return
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(text, file_name="f.csv")
    err = info.value
    assert (err.file, err.row, err.column) == ("f.csv", 2, column), str(err)
    assert "out of range" in err.detail and FLEET_RANGES[column].words() in err.detail


def _profile_text(step: timedelta = timedelta(minutes=10), rows: int = 3, **row_2: float) -> bytes:
    t0 = datetime.fromisoformat("2016-07-01T00:00:00-05:00")
    lines = [",".join(PROFILE_COLUMNS)]
    for k in range(rows):
        values = dict(PROFILE_BASE, **(row_2 if k == 1 else {}))
        lines.append(
            ",".join([(t0 + k * step).isoformat(), *(repr(values[c]) for c in PROFILE_COLUMNS[1:])])
        )
    return ("\n".join(lines) + "\n").encode()


@pytest.mark.parametrize(("column", "value", "accepted"), _cases(PROFILE_RANGES))
def test_every_profile_bound_is_enforced_where_it_is_stated(column, value, accepted) -> None:
    text = _profile_text(**{column: value})
    if accepted:
        profile = read_profile_csv(text, file_name="p.csv")
        assert getattr(profile, column)[1] == (max(value, 0.0) if column == "pv_kw" else value)
        return
    with pytest.raises(InvalidProfileError) as info:
        read_profile_csv(text, file_name="p.csv")
    err = info.value
    assert (err.file, err.row, err.column) == ("p.csv", 2, column), str(err)
    assert "out of range" in err.detail or "negative" in err.detail


@pytest.mark.parametrize(("column", "value"), [
    ("temp_outdoor_c", 1e308), ("pv_kw", 1e308), ("pv_kw", -1e308), ("ghi_w_m2", 1e308),
    ("temp_outdoor_c", -300.0),
])  # fmt: skip
def test_the_issues_absurd_profile_values_are_refused(column, value) -> None:
    with pytest.raises(InvalidProfileError) as info:
        read_profile_csv(_profile_text(**{column: value}), file_name="p.csv")
    assert (info.value.row, info.value.column) == (2, column)


@pytest.mark.parametrize(("step", "accepted"), [
    (timedelta(minutes=1), True), (timedelta(hours=1), True),
    (timedelta(seconds=59), False), (timedelta(minutes=61), False),
    (timedelta(microseconds=1), False), (timedelta(days=365), False),
], ids=["1min", "1h", "59s", "61min", "1us", "1year"])  # fmt: skip
def test_the_step_length_is_between_1_min_and_1_h(step, accepted) -> None:
    text = _profile_text(step)
    if accepted:
        assert read_profile_csv(text).t_step_h == step.total_seconds() / 3600
        return
    with pytest.raises(InvalidProfileError) as info:
        read_profile_csv(text, file_name="p.csv")
    assert (info.value.row, info.value.column) == (2, "timestamp")
    assert "step length" in info.value.detail and "between 1 min and 1 h" in info.value.detail


def test_the_demo_passes_the_checks() -> None:
    demo = demo_scenario()
    read_fleet_csv(fleet_to_csv(demo.fleet).encode())
    read_profile_csv(profile_to_csv(demo.profile).encode())


SCENARIOS = [
    (site, pv)
    for site in sites()
    for pv in PV_SOURCES
    if not (site == "golden" and pv == "pvlib_model")
]  # (measured.py refuses it)


@pytest.mark.parametrize(("site", "pv_source"), SCENARIOS)
@pytest.mark.parametrize("t_step_min", [5, 60])
def test_every_measured_scenario_passes_the_checks(site, pv_source, t_step_min) -> None:
    scenario = measured_profile(
        weather_site=site, pv_source=pv_source, days=2, t_step_min=t_step_min
    )
    back = read_profile_csv(profile_to_csv(scenario.profile).encode())
    assert back.steps == scenario.profile.steps


@pytest.mark.parametrize("site", [s for s in sites() if s != "golden"])
def test_a_whole_year_of_every_tmy_site_passes_the_checks(site) -> None:
    scenario = measured_profile(
        weather_site=site, pv_source="pvlib_model", start="01-01", days=365, t_step_min=60
    )
    assert read_profile_csv(profile_to_csv(scenario.profile).encode()).steps == 365 * 24
