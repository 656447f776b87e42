"""The public release's CSV and JSON carry only the released columns."""

from __future__ import annotations

import csv
import io
import json

import pytest

from dpflex.core.privacy import PrivacySpec, privacy_accounting
from dpflex.io.release_export import RELEASE_COLUMNS, release_csv, release_document

STAMPS = ["2016-07-11T00:00:00-05:00", "2016-07-11T00:10:00-05:00", "2016-07-11T00:20:00-05:00"]
REF = [1.25, -0.1, 3.0000000000000004]


def _privacy() -> dict:
    spec = PrivacySpec(epsilon=0.1, sensitivity_kw=3.0)
    return {**privacy_accounting(spec, 3, 1 / 6).as_dict(), "mechanism": "laplace",
            "sensitivity_kw": 3.0, "noise_scale_kw": spec.scale_kw,
            "fleet_name": "secret", "pv_kw": [9.0]}


def test_the_csv_is_timestamp_step_reference_and_reads_back_exactly() -> None:
    text = release_csv(STAMPS, REF)
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == list(RELEASE_COLUMNS) == ["timestamp", "step", "reference_kw"]
    assert rows[1:] == [[STAMPS[k], str(k), repr(REF[k])] for k in range(3)]
    assert [float(r[2]) for r in rows[1:]] == REF


def test_the_json_states_the_privacy_and_scope_and_drops_anything_else() -> None:
    doc = release_document(timestamps=STAMPS, reference_kw=REF, t_step_h=1 / 6,
                           privacy=_privacy(), released_at="2026-12-15T18:00:00+00:00")
    assert set(doc) == {"released_at", "steps", "t_step_h", "start", "end", "privacy", "scope",
                        "columns", "data"}
    assert set(doc["data"]) == set(RELEASE_COLUMNS)
    assert doc["data"]["reference_kw"] == REF
    assert doc["privacy"]["epsilon_per_step"] == pytest.approx(0.1)
    assert doc["privacy"]["epsilon_per_day"] == pytest.approx(0.3)
    assert "fleet_name" not in doc["privacy"] and "pv_kw" not in json.dumps(doc)
    assert "3 kW" in doc["scope"] and "ε = 0.1 per step" in doc["scope"]
    assert doc["start"] == STAMPS[0] and doc["end"] == STAMPS[-1] and doc["steps"] == 3


def test_a_reference_of_the_wrong_length_or_not_finite_is_refused() -> None:
    with pytest.raises(ValueError, match="2 values for 3 timestamps"):
        release_csv(STAMPS, REF[:2])
    with pytest.raises(ValueError, match="finite"):
        release_csv(STAMPS, [1.0, float("nan"), 2.0])
