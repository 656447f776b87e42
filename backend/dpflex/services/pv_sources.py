"""PV sources (docs/privacy.md, "Sources"): what an admin declares about where a
profile's PV comes from, above all its sensitivity Delta Q (``sensitivity_kw``), which the
privacy ledger of the source is computed against.

Every change is audited in its own transaction. The organisation's row is locked for
a change of Delta Q, like a release (:func:`dpflex.storage.releases.lock_organisation`), so
a release is checked either wholly before or wholly after it. Lowering Delta Q while
releases exist on the source is refused: they were spent against the larger value.
"""

from __future__ import annotations

import math
from typing import Any

from dpflex.core.errors import ConflictError, InvalidParameterError, NotFoundError
from dpflex.core.privacy import SENSITIVITY_KW_RANGE
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import releases as release_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import PvSourceRow

from .audit import Actor, record

MAX_NAME_CHARS = 200

#: what the fields of a change may hold
FIELDS = ("name", "sensitivity_kw", "latitude", "longitude")


def _number(field: str, value: Any, low: float, high: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidParameterError(field, f"must be a finite number, got {value!r}")
    if not low <= float(value) <= high:
        raise InvalidParameterError(field, f"must lie in [{low:g}, {high:g}] {unit}, got "
                                    f"{value!r}")
    return float(value)


def check_name(name: Any) -> str:
    if not isinstance(name, str) or not name.strip():
        raise InvalidParameterError("name", "must be a non-empty text")
    if len(name.strip()) > MAX_NAME_CHARS:
        raise InvalidParameterError("name", f"must have at most {MAX_NAME_CHARS} characters, "
                                    f"got {len(name.strip())}")
    return name.strip()


def check_sensitivity_kw(value: Any) -> float:
    low, high = SENSITIVITY_KW_RANGE
    return _number("sensitivity_kw", value, low, high, "kW")


def check_location(latitude: Any, longitude: Any) -> tuple[float | None, float | None]:
    """Both None, or latitude in [-90, 90] and longitude in [-180, 180] [degrees]."""
    if latitude is None and longitude is None:
        return None, None
    if latitude is None or longitude is None:
        missing = "latitude" if latitude is None else "longitude"
        raise InvalidParameterError(missing, "latitude and longitude go together: give both "
                                    "or neither")
    return (_number("latitude", latitude, -90.0, 90.0, "degrees"),
            _number("longitude", longitude, -180.0, 180.0, "degrees"))


def source_out(row: PvSourceRow, releases: int) -> dict[str, Any]:
    return {
        "id": row.id,
        "name": row.name,
        "sensitivity_kw": row.sensitivity_kw,
        "latitude": row.latitude,
        "longitude": row.longitude,
        "is_default": bool(row.is_default),
        "releasable": row.sensitivity_kw is not None,
        "releases": releases,
        "created_at": row.created_at.isoformat(),
    }


def _detail(row: PvSourceRow) -> dict[str, Any]:
    return {"name": row.name, "sensitivity_kw": row.sensitivity_kw,
            "latitude": row.latitude, "longitude": row.longitude}


def create_source(db: Database, actor: Actor, *, name: Any, sensitivity_kw: Any = None,
                  latitude: Any = None, longitude: Any = None) -> dict[str, Any]:
    """A new source of the actor's organisation (409 naming ``name`` when taken)."""
    clean = check_name(name)
    dq = None if sensitivity_kw is None else check_sensitivity_kw(sensitivity_kw)
    lat, lon = check_location(latitude, longitude)
    org = actor.organisation_id
    with db.write() as session:
        release_repo.lock_organisation(session=session, organisation_id=org)
        if source_repo.get_source_by_name(session=session, organisation_id=org,
                                          name=clean) is not None:
            raise ConflictError(f"a PV source called {clean!r} exists already", field="name")
        row = source_repo.create_source(session=session, organisation_id=org, name=clean,
                                        now=utcnow(), sensitivity_kw=dq, latitude=lat,
                                        longitude=lon)
        record(session, actor, "pv_source_created", f"pv_source {row.id}", _detail(row))
        return source_out(row, 0)


def update_source(db: Database, actor: Actor, source_id: int, changes: dict[str, Any]
                  ) -> dict[str, Any]:
    """Change the fields given in ``changes`` (of :data:`FIELDS`). Raising Delta Q is
    allowed; lowering it (or unsetting it) is refused (409) while releases exist on the
    source. Latitude and longitude are set together."""
    unknown = sorted(set(changes) - set(FIELDS))
    if unknown:
        raise InvalidParameterError(unknown[0], "is not a field of a PV source")
    org = actor.organisation_id
    with db.write() as session:
        release_repo.lock_organisation(session=session, organisation_id=org)
        row = source_repo.get_source(session=session, source_id=source_id,
                                     organisation_id=org, for_update=True)
        if row is None:
            raise NotFoundError("pv_source", source_id)
        values: dict[str, Any] = {}
        if "name" in changes:
            clean = check_name(changes["name"])
            other = source_repo.get_source_by_name(session=session, organisation_id=org,
                                                   name=clean)
            if other is not None and other.id != row.id:
                raise ConflictError(f"a PV source called {clean!r} exists already",
                                    field="name")
            values["name"] = clean
        if "latitude" in changes or "longitude" in changes:
            lat, lon = check_location(changes.get("latitude", row.latitude),
                                      changes.get("longitude", row.longitude))
            values.update(latitude=lat, longitude=lon)
        releases = source_repo.release_count(session=session, source_id=row.id)
        if "sensitivity_kw" in changes:
            new = changes["sensitivity_kw"]
            dq = None if new is None else check_sensitivity_kw(new)
            old = row.sensitivity_kw
            if releases and old is not None and (dq is None or dq < old):
                raise ConflictError(
                    f"PV source {row.name!r} has {releases} release(s) spent against "
                    f"sensitivity_kw = {old:g} kW: its sensitivity_kw can be raised, not "
                    f"lowered{' or unset' if dq is None else f' to {dq:g} kW'}",
                    field="sensitivity_kw")
            values["sensitivity_kw"] = dq
        before = _detail(row)
        if values:
            source_repo.update_source(session=session, source_id=row.id, values=values)
            session.refresh(row)
            record(session, actor, "pv_source_changed", f"pv_source {row.id}",
                   {"before": before, "after": _detail(row)})
        return source_out(row, releases)


def list_sources(db: Database, organisation_id: int) -> list[dict[str, Any]]:
    with db.read() as session:
        return [source_out(r, source_repo.release_count(session=session, source_id=r.id))
                for r in source_repo.list_sources(session=session,
                                                  organisation_id=organisation_id)]


def get_source(db: Database, organisation_id: int, source_id: int) -> dict[str, Any]:
    with db.read() as session:
        row = source_repo.get_source(session=session, source_id=source_id,
                                     organisation_id=organisation_id)
        if row is None:
            raise NotFoundError("pv_source", source_id)
        return source_out(row, source_repo.release_count(session=session, source_id=row.id))


def source_by_name(db: Database, organisation_id: int, name: str) -> dict[str, Any]:
    """The organisation's source called ``name`` (NotFoundError naming ``--name``)."""
    with db.read() as session:
        row = source_repo.get_source_by_name(session=session, organisation_id=organisation_id,
                                             name=name)
        if row is None:
            raise NotFoundError("pv_source", repr(name), field="--name")
        return source_out(row, source_repo.release_count(session=session, source_id=row.id))
