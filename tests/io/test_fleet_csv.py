"""Fleet CSV reader and writer: round trip and one test per validation rule."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from dpflex.core.errors import InputFileError, InvalidFleetError
from dpflex.core.fleet import FLEET_COLUMNS, FLEET_NUMERIC_COLUMNS, Fleet
from dpflex.io.fleet_csv import fleet_to_csv, read_fleet_csv
from payloads import UNSAFE_BUILDING_IDS

WriteCsv = Callable[..., Path]

HEADER = ",".join(FLEET_COLUMNS)
ROW_1 = "b1,2.0,10.0,5.6,2.5,3.0,1.0,22.5,23.5,23.0,23.1"
ROW_2 = "b2,2.1,9.5,5.2,2.6,2.8,0.9,22.5,23.5,23.0,22.8"
NAME = "fleet.csv"


def fleet_text(*rows: str, header: str = HEADER) -> str:
    return "\n".join([header, *rows]) + "\n"


def row_with(column: str, value: str, base: str = ROW_1) -> str:
    """``base`` with the cell of ``column`` replaced by ``value``."""
    cells = base.split(",")
    cells[FLEET_COLUMNS.index(column)] = value
    return ",".join(cells)


def rejected(write_csv: WriteCsv, text: str, encoding: str = "utf-8") -> InvalidFleetError:
    path = write_csv(text, NAME, encoding)
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(path)
    return info.value


def assert_where(
    err: InputFileError, row: int | None, column: str | None, file: str = NAME
) -> None:
    assert (err.file, err.row, err.column) == (file, row, column), str(err)


# --- valid input -------------------------------------------------------------------------


def test_it_reads_a_valid_fleet(write_csv: WriteCsv) -> None:
    fleet = read_fleet_csv(write_csv(fleet_text(ROW_1, ROW_2), NAME))
    assert fleet.building_id == ("b1", "b2")
    np.testing.assert_array_equal(fleet.cop, [2.5, 2.6])
    np.testing.assert_array_equal(fleet.temp_initial_c, [23.1, 22.8])
    assert fleet.size == 2


def test_a_fleet_round_trips_exactly() -> None:
    awkward = [0.1 + 0.2, 1 / 3, 2.0**-40, 5e-324, 1.2345678912345678, np.pi]
    n = len(awkward)
    values = {col: np.array(awkward) * (k + 1) for k, col in enumerate(FLEET_NUMERIC_COLUMNS)}
    values["temp_min_c"] = np.full(n, 22.5)
    values["temp_max_c"] = np.full(n, 23.5)
    values["temp_setpoint_c"] = 22.5 + np.array(awkward) / 10**9
    values["temp_initial_c"] = 20 + np.array(awkward)
    fleet = Fleet(tuple(f"house-{j}.street" for j in range(n)), **values)
    text = fleet_to_csv(fleet)
    assert text.splitlines()[0] == HEADER
    back = read_fleet_csv(text.encode(), file_name="x.csv")
    assert back.building_id == fleet.building_id
    for col in FLEET_NUMERIC_COLUMNS:
        np.testing.assert_array_equal(getattr(back, col), getattr(fleet, col), err_msg=col)
    assert fleet_to_csv(back) == text


def test_it_accepts_str_and_path_and_defaults_the_name_to_the_basename(
    write_csv: WriteCsv,
) -> None:
    path = write_csv(fleet_text(ROW_1, "b1" + ROW_2[2:]), "my fleet.csv")
    for source in (path, str(path)):
        with pytest.raises(InvalidFleetError) as info:
            read_fleet_csv(source)
        assert info.value.file == "my fleet.csv"


def test_it_reads_bytes_with_a_file_name() -> None:
    data = fleet_text(ROW_1, ROW_2).encode()
    assert read_fleet_csv(data, file_name="upload.csv").building_id == ("b1", "b2")
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(fleet_text(row_with("cop", "0")).encode(), file_name="upload.csv")
    assert_where(info.value, 1, "cop", file="upload.csv")


def test_bytes_without_a_file_name_get_a_generic_name() -> None:
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(b"")
    assert info.value.file == "uploaded fleet CSV"


def test_it_accepts_a_utf8_bom_crlf_and_non_ascii_ids(write_csv: WriteCsv) -> None:
    text = fleet_text("Müller" + ROW_1[2:], ROW_2).replace("\n", "\r\n")
    path = write_csv(text, NAME, "utf-8-sig")
    assert path.read_bytes().startswith(b"\xef\xbb\xbf")
    assert read_fleet_csv(path).building_id == ("Müller", "b2")


def test_it_strips_whitespace_and_accepts_any_column_order(write_csv: WriteCsv) -> None:
    header = " , ".join(reversed(FLEET_COLUMNS))
    row = " ,\t".join(reversed(ROW_1.split(",")))
    fleet = read_fleet_csv(write_csv(fleet_text(row, header=header), NAME))
    assert fleet.building_id == ("b1",)
    assert fleet.hvac_power_kw[0] == 5.6


def test_it_ignores_trailing_blank_lines_and_reads_quoted_cells(write_csv: WriteCsv) -> None:
    text = fleet_text('"b.1"' + ROW_1[2:], ROW_2) + "\n,,,,,,,,,,\n\n"
    assert read_fleet_csv(write_csv(text, NAME)).building_id == ("b.1", "b2")


def test_it_allows_zero_aperture_zero_gain_and_setpoint_on_the_band_edge(
    write_csv: WriteCsv,
) -> None:
    row = row_with("solar_aperture_m2", "0")
    row = row_with("internal_gain_kw", "0", row)
    row = row_with("temp_setpoint_c", "23.5", row)
    fleet = read_fleet_csv(write_csv(fleet_text(row), NAME))
    assert fleet.solar_aperture_m2[0] == 0.0
    assert fleet.temp_setpoint_c[0] == 23.5


def test_it_allows_an_initial_temperature_outside_the_band(write_csv: WriteCsv) -> None:
    fleet = read_fleet_csv(write_csv(fleet_text(row_with("temp_initial_c", "26.0")), NAME))
    assert fleet.temp_initial_c[0] == 26.0


def test_the_message_names_file_row_line_and_column(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, row_with("cop", "-1", ROW_2)))
    assert str(err).startswith("fleet.csv, row 2 (line 3), column 'cop': ")


# --- file-level problems -------------------------------------------------------------------


def test_it_rejects_an_empty_file(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, "")
    assert_where(err, None, None)
    assert "empty" in err.detail


def test_it_rejects_a_whitespace_only_file(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, "\n  \n")
    assert_where(err, None, None)
    assert "empty" in err.detail


def test_it_rejects_a_header_only_file(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text())
    assert_where(err, None, None)
    assert "no buildings" in err.detail


def test_it_rejects_a_latin1_file(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, "Müller" + ROW_2[2:]), "latin-1")
    assert_where(err, 2, None)
    assert "not UTF-8" in err.detail and "0xfc" in err.detail


def test_it_rejects_binary_garbage(write_csv: WriteCsv, tmp_path: Path) -> None:
    path = tmp_path / NAME
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(path)
    assert_where(info.value, None, None)
    assert "binary" in info.value.detail


def test_it_rejects_binary_garbage_without_nul_bytes(tmp_path: Path) -> None:
    path = tmp_path / NAME
    path.write_bytes(bytes(range(128, 256)))
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(path)
    assert "not UTF-8" in info.value.detail


def test_it_rejects_an_excel_workbook() -> None:
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(b"PK\x03\x04\x14\x00\x06\x00", file_name="fleet.xlsx")
    assert "xlsx" in info.value.detail


def test_it_rejects_utf16_text(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1), "utf-16")
    assert "UTF-16" in err.detail


def test_it_rejects_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InvalidFleetError) as info:
        read_fleet_csv(tmp_path / "nope.csv")
    assert_where(info.value, None, None, file="nope.csv")
    assert "cannot be read" in info.value.detail


# --- header problems (row 0) ----------------------------------------------------------


def test_it_rejects_missing_columns_naming_them_all(write_csv: WriteCsv) -> None:
    keep = [c for c in FLEET_COLUMNS if c not in ("cop", "hvac_power_kw")]
    rows = [",".join(c for c, k in zip(ROW_1.split(","), FLEET_COLUMNS, strict=True) if k in keep)]
    err = rejected(write_csv, fleet_text(*rows, header=",".join(keep)))
    assert_where(err, 0, "hvac_power_kw")
    assert "'hvac_power_kw'" in err.detail and "'cop'" in err.detail


def test_it_rejects_unknown_columns_naming_them(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1 + ",red,x", header=HEADER + ",colour,zz"))
    assert_where(err, 0, "colour")
    assert "'colour'" in err.detail and "'zz'" in err.detail


def test_it_suggests_the_right_name_for_a_misspelt_column(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, header=HEADER.replace(",cop,", ",COP,")))
    assert_where(err, 0, "cop")
    assert "did you mean 'cop'?" in err.detail


def test_it_rejects_a_duplicated_column(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1 + ",2.5", header=HEADER + ",cop"))
    assert_where(err, 0, "cop")
    assert "twice" in err.detail


def test_it_rejects_an_unnamed_column(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1 + ",", header=HEADER + ","))
    assert_where(err, 0, None)
    assert "no name" in err.detail


def test_it_rejects_a_semicolon_separated_file(write_csv: WriteCsv) -> None:
    text = fleet_text(ROW_1.replace(",", ";"), header=HEADER.replace(",", ";"))
    err = rejected(write_csv, text)
    assert_where(err, 0, None)
    assert "';'" in err.detail


# --- row and cell problems --------------------------------------------------------------


def test_it_rejects_a_row_with_too_few_cells(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, ROW_2.rsplit(",", 1)[0]))
    assert_where(err, 2, None)
    assert "10 cells" in err.detail and "11 columns" in err.detail


def test_a_row_of_one_cell_is_counted_in_the_singular(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, "B9"))
    assert_where(err, 2, None)
    assert "the row has 1 cell but the header has 11 columns" in err.detail


def test_it_rejects_a_row_with_too_many_cells(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1 + ",1.0", ROW_2))
    assert_where(err, 1, None)


def test_it_rejects_an_empty_row_between_data_rows(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, "", ROW_2))
    assert_where(err, 2, None)


def test_it_rejects_a_line_break_inside_a_cell(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text('"b\n1"' + ROW_1[2:], ROW_2))
    assert_where(err, 1, None)
    assert "line break" in err.detail


def test_it_rejects_an_empty_cell(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, row_with("hvac_power_kw", " ", ROW_2)))
    assert_where(err, 2, "hvac_power_kw")
    assert "empty" in err.detail


def test_it_rejects_a_non_numeric_cell(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(row_with("thermal_capacitance_kwh_per_c", "ten")))
    assert_where(err, 1, "thermal_capacitance_kwh_per_c")
    assert "'ten' is not a number" in err.detail


@pytest.mark.parametrize("cell", ["1_0", "١٠", "0x10", "10 kWh"])
def test_it_rejects_numbers_python_would_accept_or_with_units(
    write_csv: WriteCsv, cell: str
) -> None:
    err = rejected(write_csv, fleet_text(row_with("thermal_capacitance_kwh_per_c", cell)))
    assert_where(err, 1, "thermal_capacitance_kwh_per_c")


def test_it_hints_at_a_decimal_comma(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(row_with("cop", '"2,5"')))
    assert_where(err, 1, "cop")
    assert "decimal separator" in err.detail


@pytest.mark.parametrize("cell", ["nan", "NaN", "inf", "-inf", "Infinity", "1e999"])
def test_it_rejects_a_non_finite_cell(write_csv: WriteCsv, cell: str) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, row_with("temp_initial_c", cell, ROW_2)))
    assert_where(err, 2, "temp_initial_c")
    assert "finite" in err.detail


@pytest.mark.parametrize("cell", ["0", "-2.0", "-0.0"])
def test_it_rejects_non_positive_thermal_resistance(write_csv: WriteCsv, cell: str) -> None:
    err = rejected(write_csv, fleet_text(row_with("thermal_resistance_c_per_kw", cell)))
    assert_where(err, 1, "thermal_resistance_c_per_kw")
    assert "> 0" in err.detail


@pytest.mark.parametrize("cell", ["0", "-10"])
def test_it_rejects_non_positive_thermal_capacitance(write_csv: WriteCsv, cell: str) -> None:
    err = rejected(write_csv, fleet_text(row_with("thermal_capacitance_kwh_per_c", cell)))
    assert_where(err, 1, "thermal_capacitance_kwh_per_c")


@pytest.mark.parametrize("cell", ["0", "-5.6"])
def test_it_rejects_non_positive_hvac_power(write_csv: WriteCsv, cell: str) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, row_with("hvac_power_kw", cell, ROW_2)))
    assert_where(err, 2, "hvac_power_kw")


@pytest.mark.parametrize("cell", ["0", "-2.5"])
def test_it_rejects_non_positive_cop(write_csv: WriteCsv, cell: str) -> None:
    err = rejected(write_csv, fleet_text(row_with("cop", cell)))
    assert_where(err, 1, "cop")


def test_it_rejects_a_negative_solar_aperture(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(row_with("solar_aperture_m2", "-0.5")))
    assert_where(err, 1, "solar_aperture_m2")
    assert ">= 0" in err.detail


def test_it_rejects_a_negative_internal_gain(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(row_with("internal_gain_kw", "-0.1")))
    assert_where(err, 1, "internal_gain_kw")
    assert "negative internal gains are not supported" in err.detail


@pytest.mark.parametrize(("t_min", "t_max"), [("23.5", "23.5"), ("24", "22")])
def test_it_rejects_temp_min_not_below_temp_max(
    write_csv: WriteCsv, t_min: str, t_max: str
) -> None:
    row = row_with("temp_max_c", t_max, row_with("temp_min_c", t_min))
    err = rejected(write_csv, fleet_text(row))
    assert_where(err, 1, "temp_min_c")
    assert "temp_min_c" in err.detail and "temp_max_c" in err.detail


@pytest.mark.parametrize("setpoint", ["22.4", "23.6"])
def test_it_rejects_a_setpoint_outside_the_band(write_csv: WriteCsv, setpoint: str) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, row_with("temp_setpoint_c", setpoint, ROW_2)))
    assert_where(err, 2, "temp_setpoint_c")
    assert "comfort band" in err.detail


def test_it_rejects_a_duplicate_building_id_naming_both_rows(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, ROW_2, row_with("building_id", " b1 ", ROW_2)))
    assert_where(err, 3, "building_id")
    assert "rows 1 and 3" in err.detail


def test_it_rejects_an_empty_building_id(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1, row_with("building_id", "", ROW_2)))
    assert_where(err, 2, "building_id")
    assert "empty" in err.detail


UNSAFE_IDS = [
    *(pytest.param(v, id=k) for k, v in UNSAFE_BUILDING_IDS.items()),
    pytest.param(".hidden", id="leading-dot"),
    pytest.param("b 1", id="inner-space"),
    pytest.param("b;1", id="semicolon"),
    pytest.param("b\u202e1", id="bidi-override"),
    pytest.param("b" * 65, id="65-chars"),
]


@pytest.mark.parametrize("bad_id", UNSAFE_IDS)
def test_it_rejects_a_building_id_outside_the_safe_pattern(write_csv: WriteCsv,
                                                           bad_id: str) -> None:
    cell = '"' + bad_id.replace('"', '""') + '"'
    err = rejected(write_csv, fleet_text(ROW_1, row_with("building_id", cell, ROW_2)))
    assert_where(err, 2, "building_id")
    assert "not allowed" in err.detail and "64" in err.detail


@pytest.mark.parametrize("good_id", ["b", "7", "_x", "Haus-12.a_3", "Müller", "東京1",
                                     "b" * 64])
def test_it_accepts_letters_digits_underscore_dot_and_dash_ids(write_csv: WriteCsv,
                                                               good_id: str) -> None:
    fleet = read_fleet_csv(write_csv(fleet_text(row_with("building_id", good_id, ROW_1)),
                                     NAME))
    assert fleet.building_id == (good_id,)


def test_it_reports_the_first_problem_in_file_order(write_csv: WriteCsv) -> None:
    row_1 = row_with("cop", "abc", row_with("hvac_power_kw", "-1"))
    err = rejected(write_csv, fleet_text(row_1, ROW_2 + ",9"))
    assert_where(err, 1, "hvac_power_kw")


# --- writer ----------------------------------------------------------------------------


@pytest.mark.parametrize("bad_id", ["", " b1", "b\n1"])
def test_the_writer_rejects_ids_that_would_not_read_back(bad_id: str) -> None:
    fleet = read_fleet_csv(fleet_text(ROW_1).encode())
    bad = Fleet((bad_id,), *(getattr(fleet, c) for c in FLEET_NUMERIC_COLUMNS))
    with pytest.raises(ValueError, match="building_id"):
        fleet_to_csv(bad)


# --- optional columns: compressor protection and the state a run starts in ---------------

OPT_HEADER = HEADER + ",min_on_minutes,min_off_minutes,hvac_on_initial,spell_initial_minutes"


def test_it_reads_the_optional_compressor_columns_empty_cells_not_given(
    write_csv: WriteCsv,
) -> None:
    text = fleet_text(ROW_1 + ",20,10.5,1,3", ROW_2 + ",,,,", header=OPT_HEADER)
    fleet = read_fleet_csv(write_csv(text, NAME))
    np.testing.assert_array_equal(fleet.min_on_minutes, [20.0, np.nan])
    np.testing.assert_array_equal(fleet.min_off_minutes, [10.5, np.nan])
    np.testing.assert_array_equal(fleet.hvac_on_initial, [1.0, np.nan])
    np.testing.assert_array_equal(fleet.spell_initial_minutes, [3.0, np.nan])
    # written back with the columns some building gives, read back bit-identically
    out = fleet_to_csv(fleet)
    assert out.splitlines()[0] == OPT_HEADER
    assert out.splitlines()[2].endswith(",,,,")
    assert fleet_to_csv(read_fleet_csv(out.encode(), file_name="x.csv")) == out


def test_a_fleet_without_the_optional_columns_gives_none_and_writes_none(
    write_csv: WriteCsv,
) -> None:
    fleet = read_fleet_csv(write_csv(fleet_text(ROW_1), NAME))
    assert np.isnan(fleet.min_on_minutes).all() and np.isnan(fleet.spell_initial_minutes).all()
    assert fleet_to_csv(fleet).splitlines()[0] == HEADER


@pytest.mark.parametrize(("column", "cell"), [
    ("min_on_minutes", "-1"), ("min_on_minutes", "240.5"), ("min_off_minutes", "300"),
    ("spell_initial_minutes", "-5"), ("min_off_minutes", "ten"),
])
def test_it_rejects_optional_values_out_of_range_naming_row_and_column(
    write_csv: WriteCsv, column: str, cell: str,
) -> None:
    header = HEADER + f",{column},hvac_on_initial"
    err = rejected(write_csv, fleet_text(ROW_1 + ",5,0", ROW_2 + f",{cell},0", header=header))
    assert_where(err, 2, column)


def test_it_accepts_the_range_ends_of_the_minimums(write_csv: WriteCsv) -> None:
    text = fleet_text(ROW_1 + ",0,240", header=HEADER + ",min_on_minutes,min_off_minutes")
    fleet = read_fleet_csv(write_csv(text, NAME))
    assert fleet.min_on_minutes.tolist() == [0.0] and fleet.min_off_minutes.tolist() == [240.0]


def test_it_reads_the_maximum_of_starts_and_refuses_it_outside_1_to_60(
    write_csv: WriteCsv,
) -> None:
    header = HEADER + ",max_starts_per_hour"
    fleet = read_fleet_csv(write_csv(fleet_text(ROW_1 + ",3", ROW_2 + ",", header=header),
                                     NAME))
    np.testing.assert_array_equal(fleet.max_starts_per_hour, [3.0, np.nan])
    out = fleet_to_csv(fleet)
    assert out.splitlines()[0] == header
    assert fleet_to_csv(read_fleet_csv(out.encode(), file_name="x.csv")) == out
    for cell in ("0.5", "61", "many"):
        err = rejected(write_csv, fleet_text(ROW_1 + ",3", ROW_2 + f",{cell}", header=header))
        assert_where(err, 2, "max_starts_per_hour")


def test_it_rejects_an_initial_state_other_than_0_or_1(write_csv: WriteCsv) -> None:
    err = rejected(write_csv, fleet_text(ROW_1 + ",0.5", header=HEADER + ",hvac_on_initial"))
    assert_where(err, 1, "hvac_on_initial")
    assert "0 (OFF) or 1 (ON)" in str(err)


def test_it_rejects_an_initial_spell_without_its_state(write_csv: WriteCsv) -> None:
    header = HEADER + ",hvac_on_initial,spell_initial_minutes"
    err = rejected(write_csv, fleet_text(ROW_1 + ",1,5", ROW_2 + ",,5", header=header))
    assert_where(err, 2, "spell_initial_minutes")
