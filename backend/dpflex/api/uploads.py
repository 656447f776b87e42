"""Read a fleet, profile or forecast from a request: multipart (``name``, ``file``) or JSON.

Whatever the form, the content goes through the same readers as the CLI
(``read_fleet_csv`` / ``read_profile_csv`` / ``read_forecast_csv``), so every check,
message, row and column is the same. A CSV file is split into a table; JSON rows become
the table's rows directly, in order (row N of an error is list item N - 1), with the
known columns present in any item as the header, then unknown keys. The bytes counted
and hashed for a JSON upload are those of the CSV file the rows stand for.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

from starlette.datastructures import UploadFile
from starlette.requests import Request

from dpflex.core.errors import InputFileError, InvalidParameterError
from dpflex.io._csv import CsvTable, decode_text, table_from_records, write_csv
from dpflex.services.datasets import UploadedFile

from .errors import UnsupportedMediaTypeError

MAX_NAME_CHARS = 200
JSON_FILE_NAME = "request body (JSON)"


@dataclass(frozen=True)
class Upload:
    """What the request carried: the file (:class:`UploadedFile`: the display name, the
    CSV bytes as uploaded or the CSV file JSON rows stand for, the file name error
    messages use, the rows of a JSON upload as a table) and ``pv_source_id``, the PV
    source a profile names (None: not given)."""

    file: UploadedFile
    pv_source_id: int | None = None


def _clean_name(value: object, default: str) -> str:
    if value is None:
        return default
    if not isinstance(value, str):
        raise InvalidParameterError("name", "must be a string")
    name = value.strip()
    if not name:
        return default
    if len(name) > MAX_NAME_CHARS:
        raise InvalidParameterError("name", f"must be at most {MAX_NAME_CHARS} characters, "
                                    f"got {len(name)}")
    return name


def _cell(value: object, *, row: int, column: str, error: type[InputFileError]) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        raise error(JSON_FILE_NAME, f"{value!r} is not a number", row=row, column=column)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, str):
        return value
    raise error(JSON_FILE_NAME, f"must be a number or a string, got a JSON "
                f"{'array' if isinstance(value, list) else 'object'}", row=row, column=column)


def json_rows_to_table(
    items: object, *, key: str, columns: Sequence[str], error: type[InputFileError]
) -> tuple[CsvTable, bytes]:
    """The table of a JSON list of row objects (``items``), header ``columns`` first, and
    the bytes of the CSV file it stands for."""
    if not isinstance(items, list):
        raise error(JSON_FILE_NAME, f"'{key}' must be a list of objects, one per row")
    header = [c for c in columns if any(isinstance(it, dict) and c in it for it in items)]
    for row, item in enumerate(items, start=1):
        if not isinstance(item, dict):
            raise error(JSON_FILE_NAME, f"item {row - 1} of '{key}' must be an object",
                        row=row)
        for name in item:
            if name not in header:
                header.append(str(name))
    if not header:
        header = list(columns)
    rows = []
    for row, item in enumerate(items, start=1):
        assert isinstance(item, dict)
        rows.append([_cell(item.get(c), row=row, column=c, error=error) for c in header])
    data = write_csv(header, rows).encode("utf-8")
    decode_text(data, JSON_FILE_NAME, error)  # file-wide checks (NUL bytes)
    records = [(0, tuple(c.strip() for c in header))]
    records += [(row, tuple(c.strip() for c in cells)) for row, cells in enumerate(rows, 1)]
    return table_from_records(records, JSON_FILE_NAME, error), data


def _source_id(value: object) -> int | None:
    """The ``pv_source_id`` of an upload: None, or an id (a JSON integer or form text)."""
    if value is None or value == "":
        return None
    text = value if isinstance(value, str) else None
    if isinstance(value, int) and not isinstance(value, bool):
        number = value
    elif text is not None and text.strip().isdigit():
        number = int(text.strip())
    else:
        raise InvalidParameterError("pv_source_id", f"must be a PV source id (an integer >= "
                                    f"1), got {value!r}")
    if not 1 <= number <= 2**31 - 1:
        raise InvalidParameterError("pv_source_id", f"must be an integer in [1, {2**31 - 1}], "
                                    f"got {number}")
    return number


async def read_upload(
    request: Request,
    *,
    rows_key: str,
    columns: Sequence[str],
    error: type[InputFileError],
    default_name: str,
) -> Upload:
    """The upload of a POST /api/fleets or /api/profiles request."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type == "multipart/form-data":
        form = await request.form(max_files=1, max_fields=4)
        file = form.get("file")
        if file is None:
            raise InvalidParameterError("file", "the multipart form needs a 'file' part "
                                        "holding the CSV")
        file_name: str | None
        if isinstance(file, UploadFile):
            data = await file.read()
            file_name = file.filename or None
        else:
            data, file_name = str(file).encode("utf-8"), None
        name = _clean_name(form.get("name"), file_name or default_name)
        return Upload(UploadedFile(name, data, file_name),
                      pv_source_id=_source_id(form.get("pv_source_id")))
    if content_type == "application/json" or content_type.endswith("+json"):
        raw = await request.body()
        try:
            body = json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise error(JSON_FILE_NAME, f"the body is not valid JSON: {exc}") from exc
        if not isinstance(body, dict):
            raise error(JSON_FILE_NAME, f"the body must be a JSON object with 'name' and "
                        f"'{rows_key}'")
        name = _clean_name(body.get("name"), default_name)
        if rows_key not in body:
            raise error(JSON_FILE_NAME, f"the body has no '{rows_key}' list")
        table, data = json_rows_to_table(body[rows_key], key=rows_key, columns=columns,
                                         error=error)
        return Upload(UploadedFile(name, data, JSON_FILE_NAME, table),
                      pv_source_id=_source_id(body.get("pv_source_id")))
    raise UnsupportedMediaTypeError(content_type,
                                    "multipart/form-data (name, file) or application/json")
