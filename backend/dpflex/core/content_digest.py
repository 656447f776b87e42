"""What an uploaded dataset holds, as one digest: the SHA-256 of a canonical serialisation
of its parsed rows, so the same data saved again with other line endings, another column
order or other number formatting (``1.5``, ``1.50``, ``15e-1``) has the same digest.

Rows keep their order (a fleet's building order and a profile's steps are part of the
data); columns are taken in the order of the format (docs/formats.md), numbers as the
shortest text that reads back to the same float, a value not given (nan) as ``null``,
timestamps as ISO 8601 with their UTC offset.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable

import numpy as np

from .fleet import FLEET_NUMERIC_COLUMNS, FLEET_OPTIONAL_COLUMNS, Fleet
from .profile import Profile


def _numbers(values: Iterable[float]) -> list[str | None]:
    return [None if math.isnan(v) else repr(float(v)) for v in values]


def _digest(kind: str, columns: dict[str, object]) -> str:
    text = json.dumps({"kind": kind, "columns": columns}, separators=(",", ":"),
                      ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def fleet_digest(fleet: Fleet) -> str:
    """The content digest of a fleet (its buildings in order, every column)."""
    columns: dict[str, object] = {"building_id": list(fleet.building_id)}
    for name in FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS:
        columns[name] = _numbers(np.asarray(getattr(fleet, name)).tolist())
    return _digest("fleet", columns)


def profile_digest(profile: Profile) -> str:
    """The content digest of a profile (its steps in order, the step length)."""
    columns: dict[str, object] = {
        "timestamp": [t.isoformat() for t in profile.timestamp],
        "t_step_h": repr(float(profile.t_step_h)),
        "pv_kw": _numbers(profile.pv_kw.tolist()),
        "temp_outdoor_c": _numbers(profile.temp_outdoor_c.tolist()),
        "ghi_w_m2": _numbers(profile.ghi_w_m2.tolist()),
        "base_load_kw": (None if profile.base_load_kw is None
                         else _numbers(profile.base_load_kw.tolist())),
    }
    return _digest("profile", columns)
