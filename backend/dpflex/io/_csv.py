"""Shared helpers of the CSV readers: decoding, splitting into cells, header and cell checks.

Every helper raises the ``InputFileError`` subclass it is given, so that a fleet file
raises ``InvalidFleetError`` and a profile file ``InvalidProfileError``. Row numbers are
1-based data rows (the header is row 0), so row N is line N + 1 of the file; the helpers
keep that true by rejecting records that span several lines (a line break inside a quoted
cell) and empty rows between data rows.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from dpflex.core.errors import InputFileError
from dpflex.text import plural

#: What the readers accept as ``source``: a path, or the raw bytes of an uploaded file.
CsvSource = str | os.PathLike[str] | bytes | bytearray | memoryview

# A plain decimal number: optional sign, digits with an optional '.', optional exponent.
# Stricter than float(), which also takes '1_000', non-ASCII digits, 'nan' and 'inf'.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_DECIMAL_COMMA = re.compile(r"[+-]?\d+,\d+", re.ASCII)


@dataclass(frozen=True)
class CsvTable:
    """A CSV file split into stripped cells.

    Attributes
    ----------
    file : name of the file, as the user knows it
    header : column names, stripped, in file order
    rows : data rows as ``(row, cells)``; ``row`` is the 1-based data row number
    """

    file: str
    header: tuple[str, ...]
    rows: tuple[tuple[int, tuple[str, ...]], ...]


def load_text(
    source: CsvSource,
    *,
    file_name: str | None,
    default_name: str,
    error: type[InputFileError],
) -> tuple[str, str]:
    """Read ``source`` and decode it as UTF-8 (an optional BOM is dropped).

    Parameters
    ----------
    source : a path (``str`` or path-like), or the file's content as bytes
    file_name : name for messages; default: the basename of a path, else ``default_name``
    default_name : name for messages when ``source`` is bytes and ``file_name`` is None
    error : the error class to raise

    Returns
    -------
    (text, name) : the decoded text and the file name used in messages
    """
    if isinstance(source, bytes | bytearray | memoryview):
        data = bytes(source)
        name = file_name if file_name is not None else default_name
    else:
        path = os.fspath(source)
        name = file_name if file_name is not None else os.path.basename(path)
        try:
            with open(path, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise error(name, f"cannot be read ({exc.strerror or exc})") from exc
    return decode_text(data, name, error), name


def decode_text(data: bytes, name: str, error: type[InputFileError]) -> str:
    """Decode CSV bytes as UTF-8, rejecting empty, binary and non-UTF-8 content.

    Parameters
    ----------
    data : the file's bytes
    name : file name for messages
    error : the error class to raise

    Returns
    -------
    str : the text, without a leading UTF-8 BOM
    """
    if not data:
        raise error(name, "the file is empty (0 bytes)")
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise error(name, "the file is UTF-16 text; save it as UTF-8 CSV")
    if data.startswith(b"PK\x03\x04"):
        raise error(name, "this is a ZIP archive (an Excel .xlsx workbook?), not a CSV text file")
    if b"\x00" in data:
        raise error(name, "the file contains NUL bytes: it is binary data, not a CSV text file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise error(
            name,
            f"the file is not UTF-8 text (byte 0x{data[exc.start]:02x} at byte offset"
            f" {exc.start}); it may be Latin-1 or Windows-1252 encoded: save it as UTF-8 CSV",
            row=line - 1,
        ) from exc
    if not text.strip():
        raise error(name, "the file is empty (only whitespace)")
    return text


def split_table(text: str, name: str, error: type[InputFileError]) -> CsvTable:
    """Split CSV text into a stripped header and stripped data rows.

    Blank rows (no cells, or only empty cells) at the end of the file are ignored; a blank
    row followed by more data is an error, as is a record spanning several lines.

    Parameters
    ----------
    text : decoded CSV text
    name : file name for messages
    error : the error class to raise

    Returns
    -------
    CsvTable
    """
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    records: list[tuple[int, tuple[str, ...]]] = []
    row = -1
    try:
        for record in reader:
            row += 1
            if reader.line_num != row + 1:
                raise error(
                    name,
                    "a quoted cell contains a line break (or a quote is not closed);"
                    " each record must be on one line",
                    row=row,
                )
            records.append((row, tuple(cell.strip() for cell in record)))
    except csv.Error as exc:
        raise error(name, f"malformed CSV: {exc}", row=reader.line_num - 1) from exc

    return table_from_records(records, name, error)


def table_from_records(
    records: list[tuple[int, tuple[str, ...]]], name: str, error: type[InputFileError]
) -> CsvTable:
    """The table of stripped records ``(row, cells)``, the header first (row 0).

    Blank records at the end are dropped; any other blank record is an error, as is a
    cell holding a line break (it could not stand on its row's line of a CSV file).
    """
    records = list(records)
    for row, cells in records:
        if any("\n" in c or "\r" in c for c in cells):
            raise error(
                name,
                "a quoted cell contains a line break (or a quote is not closed);"
                " each record must be on one line",
                row=row,
            )
    # Drop trailing blank rows; any other blank row is an error.
    while records and not any(records[-1][1]):
        records.pop()
    if not records:
        raise error(name, "the file is empty (no header)")
    header = records[0][1]
    data = tuple(records[1:])
    for row, cells in data:
        if not any(cells):
            raise error(name, "empty row between data rows", row=row)
    return CsvTable(name, header, data)


def read_table(
    source: CsvSource | CsvTable,
    *,
    file_name: str | None,
    default_name: str,
    error: type[InputFileError],
) -> CsvTable:
    """``source`` split into a table (see :func:`load_text` and :func:`split_table`); a
    :class:`CsvTable` (e.g. built from JSON rows) is taken as it is."""
    if isinstance(source, CsvTable):
        return source
    text, name = load_text(source, file_name=file_name, default_name=default_name, error=error)
    return split_table(text, name, error)


MAX_HEADER_COLUMNS = 256
"""A header with more columns is refused before any name is looked at (every format has
fewer than 20 columns; a fuzzy match per unknown name is too slow for 200,000 of them)."""
MAX_HEADER_CHARS = 64 * 1024
"""A header line longer than this [characters] is refused the same way."""
MAX_SUGGESTIONS = 10
"""Unknown columns named (each with its "did you mean") in one message; the rest counted."""


def _quoted(names: Sequence[str]) -> str:
    return ", ".join(f"'{n}'" for n in names)


def _suggestion(name: str, known: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest known name (case-insensitive), or ''."""
    by_lower = {k.lower(): k for k in known}
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=1)
    return f" (did you mean '{by_lower[close[0]]}'?)" if close else ""


def check_header(
    table: CsvTable,
    *,
    required: Sequence[str],
    optional: Sequence[str] = (),
    error: type[InputFileError],
) -> dict[str, int]:
    """Check the header names and return the position of each column.

    Header errors are reported on row 0 (the header line). A header of more than
    :data:`MAX_HEADER_COLUMNS` columns or :data:`MAX_HEADER_CHARS` characters is refused
    before its names are matched; at most :data:`MAX_SUGGESTIONS` unknown names get a
    "did you mean".

    Parameters
    ----------
    table : the split file
    required : columns that must be present
    optional : columns that may be present
    error : the error class to raise

    Returns
    -------
    dict : column name -> 0-based cell index
    """
    header = table.header
    known = (*required, *optional)
    if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
        sep = "';'" if ";" in header[0] else "a tab"
        raise error(
            table.file,
            f"the header has a single column; the file seems to use {sep} as separator,"
            " but a CSV file must use ','",
            row=0,
        )
    if len(header) > MAX_HEADER_COLUMNS:
        raise error(
            table.file,
            f"the header has {len(header)} columns, more than the {MAX_HEADER_COLUMNS} read;"
            f" allowed columns are {_quoted(known)}",
            row=0,
        )
    header_chars = sum(len(col) for col in header) + len(header) - 1
    if header_chars > MAX_HEADER_CHARS:
        raise error(
            table.file,
            f"the header line has {header_chars} characters, more than the"
            f" {MAX_HEADER_CHARS} read; allowed columns are {_quoted(known)}",
            row=0,
        )
    position: dict[str, int] = {}
    for i, col in enumerate(header):
        if col == "":
            raise error(
                table.file,
                f"column {i + 1} of the header has no name (a trailing comma?)",
                row=0,
            )
        if col in position:
            raise error(
                table.file,
                f"column '{col}' appears twice (columns {position[col] + 1} and {i + 1})",
                row=0,
                column=col,
            )
        position[col] = i
    missing = [c for c in required if c not in position]
    unknown = [c for c in header if c not in known]
    unknown_text = ""
    if unknown:
        parts = [f"'{col}'" + _suggestion(col, known) for col in unknown[:MAX_SUGGESTIONS]]
        if len(unknown) > MAX_SUGGESTIONS:
            parts.append(f"and {len(unknown) - MAX_SUGGESTIONS} more")
        unknown_text = f"unknown column{'s' if len(unknown) > 1 else ''}: " + ", ".join(parts)
    if missing:
        detail = f"missing column{'s' if len(missing) > 1 else ''}: {_quoted(missing)}"
        if unknown_text:
            detail += "; " + unknown_text
        raise error(table.file, detail, row=0, column=missing[0])
    if unknown:
        raise error(
            table.file,
            unknown_text + f"; allowed columns are {_quoted(known)}",
            row=0,
            column=unknown[0],
        )
    return position


def iter_records(
    table: CsvTable, position: dict[str, int], error: type[InputFileError]
) -> Iterator[tuple[int, dict[str, str]]]:
    """Yield each data row as ``(row, {column: cell})``, in file column order.

    Raises ``error`` for a row whose number of cells differs from the header's, when
    that row is reached (so earlier rows' errors come first).
    """
    width = len(table.header)
    for row, cells in table.rows:
        if len(cells) != width:
            raise error(
                table.file,
                f"the row has {plural(len(cells), 'cell')} but the header has "
                f"{plural(width, 'column')}",
                row=row,
            )
        yield row, {col: cells[i] for col, i in position.items()}


def parse_float(
    cell: str, *, file: str, row: int, column: str, error: type[InputFileError]
) -> float:
    """Parse a stripped cell as a finite decimal number.

    Parameters
    ----------
    cell : the stripped cell text
    file, row, column : where the cell is, for messages
    error : the error class to raise

    Returns
    -------
    float : the value (finite)
    """
    if cell == "":
        raise error(file, "the cell is empty; a number is required", row=row, column=column)
    if _NON_FINITE.fullmatch(cell):
        raise error(file, f"'{cell}' is not a finite number", row=row, column=column)
    if not _NUMBER.fullmatch(cell):
        hint = ""
        if _DECIMAL_COMMA.fullmatch(cell):
            hint = " (use '.' as the decimal separator)"
        raise error(file, f"'{cell}' is not a number{hint}", row=row, column=column)
    value = float(cell)
    if not math.isfinite(value):
        raise error(file, f"'{cell}' is too large (not a finite number)", row=row, column=column)
    return value


def format_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (Python's float repr)."""
    return repr(float(value))


def write_csv(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Join a header and rows of already formatted cells into CSV text ('\\n' line ends)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()
