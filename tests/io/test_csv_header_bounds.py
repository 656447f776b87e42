"""The header of an uploaded CSV is bounded before its names are matched: a header of
200,000 unknown columns, or one enormous name, is refused by size without a single fuzzy
"did you mean", and a header with many unknown names suggests for the first few only."""

from __future__ import annotations

import pytest

from dpflex.core.errors import InvalidFleetError, InvalidProfileError
from dpflex.core.fleet import FLEET_COLUMNS
from dpflex.io import _csv
from dpflex.io.fleet_csv import read_fleet_csv
from dpflex.io.profile_csv import read_profile_csv


@pytest.fixture
def fuzzy_calls(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The names :func:`dpflex.io._csv._suggestion` is asked to match."""
    calls: list[str] = []
    real = _csv._suggestion

    def counting(name: str, known: object) -> str:
        calls.append(name)
        return real(name, known)  # type: ignore[arg-type]

    monkeypatch.setattr(_csv, "_suggestion", counting)
    return calls


def test_two_hundred_thousand_columns_are_refused_before_matching(fuzzy_calls) -> None:
    header = ",".join(f"c{i}" for i in range(200_000))
    with pytest.raises(InvalidFleetError) as err:
        read_fleet_csv((f"{header}\n" + ",".join("1" for _ in range(200_000)) + "\n").encode(),
                       file_name="wide.csv")
    assert "the header has 200000 columns, more than the 256 read" in str(err.value)
    assert err.value.row == 0
    assert fuzzy_calls == []


def test_one_enormous_column_name_is_refused_before_matching(fuzzy_calls) -> None:
    header = ",".join((*FLEET_COLUMNS[:-1], "x" * 70_000))
    with pytest.raises(InvalidFleetError) as err:
        read_fleet_csv(f"{header}\n".encode(), file_name="long.csv")
    assert "more than the 65536 read" in str(err.value)
    assert fuzzy_calls == []


def test_the_bound_itself_is_still_read(fuzzy_calls) -> None:
    header = ",".join((*FLEET_COLUMNS, *(f"extra{i}" for i in range(256 - len(FLEET_COLUMNS)))))
    with pytest.raises(InvalidFleetError) as err:
        read_fleet_csv(f"{header}\n".encode(), file_name="at-bound.csv")
    assert "unknown columns: 'extra0'" in str(err.value)
    assert f"and {256 - len(FLEET_COLUMNS) - 10} more" in str(err.value)
    assert len(fuzzy_calls) == 10


def test_a_misspelt_column_still_gets_its_suggestion(fuzzy_calls) -> None:
    text = "timestamp,pv_kww,temp_outdoor_c,ghi_w_m2\n2024-07-01T00:00:00+00:00,1,2,3\n"
    with pytest.raises(InvalidProfileError) as err:
        read_profile_csv(text.encode(), file_name="typo.csv")
    assert "'pv_kww' (did you mean 'pv_kw'?)" in str(err.value)
    assert fuzzy_calls == ["pv_kww"]
