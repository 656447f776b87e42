"""A live step's commands (docs/live.md, Deciding step k, 4).

One command per controllable unit: ``{command_id, building_id, hvac_on, valid_from,
valid_until}``, valid from t_k until t_{k+1} + ttl. The id is a function of (session, k,
building) only, so a step decided twice (after a crash) gives the same ids.
"""

from __future__ import annotations

import hashlib
import math
from datetime import datetime, timedelta

from ..errors import InvalidParameterError

#: Hex characters of a command id (64 bits).
COMMAND_ID_HEX = 16
_DOMAIN = b"dpflex.live.command.v1"


def command_id(session_id: int, k: int, building_id: str) -> str:
    """The id of the command of ``building_id`` at step ``k`` of session ``session_id``:
    the first 16 hex characters of SHA-256 over the three, unambiguously encoded."""
    if isinstance(session_id, bool) or not isinstance(session_id, int) or session_id < 0:
        raise InvalidParameterError("session_id", f"must be an integer >= 0, got {session_id!r}")
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise InvalidParameterError("k", f"must be an integer >= 0, got {k!r}")
    if not isinstance(building_id, str) or not building_id:
        raise InvalidParameterError("building_id", f"must be a non-empty string, got "
                                                   f"{building_id!r}")
    building = building_id.encode("utf-8")
    message = b"\0".join([_DOMAIN, str(session_id).encode(), str(k).encode(),
                          str(len(building)).encode(), building])
    return hashlib.sha256(message).hexdigest()[:COMMAND_ID_HEX]


def command_window(t_k: datetime, t_step_h: float, ttl_s: float) -> tuple[datetime, datetime]:
    """(valid_from, valid_until) = (t_k, t_k + Δ + ttl) of step k's commands."""
    if isinstance(ttl_s, bool) or not isinstance(ttl_s, int | float) or not (
            math.isfinite(ttl_s) and ttl_s >= 0):
        raise InvalidParameterError("command_ttl_s", f"must be a number of seconds >= 0, "
                                                     f"got {ttl_s!r}")
    if t_k.tzinfo is None:
        raise InvalidParameterError("t_k", "must be timezone-aware (UTC)")
    step = timedelta(microseconds=round(t_step_h * 3600e6))
    return t_k, t_k + step + timedelta(seconds=float(ttl_s))
