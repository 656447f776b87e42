"""Fleet repository: every query on ``fleets`` and ``buildings``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS, FLEET_OPTIONAL_COLUMNS, Fleet
from dpflex.storage.models import BuildingRow, FleetRow


def create_fleet(  # noqa: PLR0913  keyword-only, one per column of fleets
    *,
    session: Session,
    organisation_id: int,
    name: str,
    fleet: Fleet,
    sha256: str,
    now: datetime,
    file_name: str | None = None,
    key: str | None = None,
    provenance: dict[str, Any] | None = None,
    stored_bytes: int = 0,
) -> FleetRow:
    """Insert a fleet of the organisation and its buildings (one bulk insert); returns
    the fleet row. ``stored_bytes``: the size of the file it came from [bytes]."""
    row = FleetRow(
        organisation_id=organisation_id, stored_bytes=stored_bytes,
        name=name, key=key, n_buildings=fleet.size,
        hvac_power_total_kw=float(fleet.hvac_power_kw.sum()), file_name=file_name,
        sha256=sha256, provenance=provenance, created_at=now,
    )
    session.add(row)
    session.flush()
    columns = {c: getattr(fleet, c).tolist() for c in FLEET_NUMERIC_COLUMNS}
    # optional columns: nan (not given) is stored as NULL
    optional = {c: [None if np.isnan(v) else v for v in getattr(fleet, c).tolist()]
                for c in FLEET_OPTIONAL_COLUMNS}
    records = [
        {"fleet_id": row.id, "position": j, "building_id": bid,
         **{c: columns[c][j] for c in FLEET_NUMERIC_COLUMNS},
         **{c: optional[c][j] for c in FLEET_OPTIONAL_COLUMNS}}
        for j, bid in enumerate(fleet.building_id)
    ]
    session.execute(insert(BuildingRow), records)
    return row


def get_fleet(*, session: Session, fleet_id: int, for_update: bool = False,
              organisation_id: int | None = None) -> FleetRow | None:
    """The fleet, or None; with ``organisation_id`` only if it belongs to it."""
    stmt = select(FleetRow).where(FleetRow.id == fleet_id)
    if organisation_id is not None:
        stmt = stmt.where(FleetRow.organisation_id == organisation_id)
    if for_update:
        stmt = stmt.with_for_update()
    return session.scalars(stmt).one_or_none()


def get_fleet_by_key(*, session: Session, organisation_id: int, key: str) -> FleetRow | None:
    return session.scalars(select(FleetRow).where(
        FleetRow.organisation_id == organisation_id, FleetRow.key == key)).one_or_none()


def fleets_like(*, session: Session, organisation_id: int, n_buildings: int,
                hvac_power_total_kw: float) -> list[FleetRow]:
    """The organisation's fleets, oldest first, with this many buildings and this total
    rated power [kW]: the only ones that can hold the same buildings."""
    return list(session.scalars(select(FleetRow).where(
        FleetRow.organisation_id == organisation_id, FleetRow.n_buildings == n_buildings,
        FleetRow.hvac_power_total_kw == hvac_power_total_kw).order_by(FleetRow.id)))


def list_fleets(*, session: Session, organisation_id: int, limit: int, offset: int
                ) -> list[FleetRow]:
    stmt = (select(FleetRow).where(FleetRow.organisation_id == organisation_id)
            .order_by(FleetRow.id.desc()).limit(limit).offset(offset))
    return list(session.scalars(stmt))


def load_fleet(*, session: Session, fleet_id: int) -> Fleet:
    """The stored buildings as a :class:`Fleet`, in upload order (bit-identical values)."""
    names = FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS
    cols = [BuildingRow.building_id, *(getattr(BuildingRow, c) for c in names)]
    rows = session.execute(
        select(*cols).where(BuildingRow.fleet_id == fleet_id).order_by(BuildingRow.position)
    ).all()
    ids = tuple(r[0] for r in rows)
    # NULL (an optional column not given) becomes nan
    arrays = np.array([[np.nan if v is None else v for v in r[1:]] for r in rows],
                      dtype=np.float64).reshape(len(rows), len(names))
    return Fleet(ids, *(arrays[:, i].copy() for i in range(len(names))))


def list_buildings(*, session: Session, fleet_id: int, limit: int, offset: int
                   ) -> list[BuildingRow]:
    """``limit`` buildings of the fleet from ``offset``, in upload order."""
    return list(session.scalars(
        select(BuildingRow).where(BuildingRow.fleet_id == fleet_id)
        .order_by(BuildingRow.position).limit(limit).offset(offset)))


def delete_fleet(*, session: Session, fleet_id: int) -> None:
    """Delete a fleet and its buildings (runs keep their results, fleet_id set NULL)."""
    session.execute(delete(BuildingRow).where(BuildingRow.fleet_id == fleet_id))
    session.execute(delete(FleetRow).where(FleetRow.id == fleet_id))
