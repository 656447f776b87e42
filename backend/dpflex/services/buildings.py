"""Buildings: a fleet's buildings table (paged), and what a succeeded run stored per
building with the comfort band of its fleet, read for the buildings routes (private
data, docs/privacy.md: the caller's organisation only)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS, FLEET_OPTIONAL_COLUMNS
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.database import Database
from dpflex.storage.models import RunStatus
from dpflex.storage.runs import BuildingRecord


@dataclass(frozen=True)
class BuildingsPage:
    """``buildings``: one page of a fleet's buildings (position, building_id, every
    numeric column, and each optional column or None where the fleet gives none);
    ``total``: how many the fleet has."""

    total: int
    buildings: list[dict[str, Any]]


def fleet_buildings(db: Database, fleet_id: int, organisation_id: int, *, limit: int,
                    offset: int) -> BuildingsPage:
    """``limit`` buildings of the organisation's fleet from ``offset``, in upload order."""
    with db.read() as session:
        fleet = fleet_repo.get_fleet(session=session, fleet_id=fleet_id,
                                     organisation_id=organisation_id)
        if fleet is None:
            raise NotFoundError("fleet", fleet_id)
        rows = fleet_repo.list_buildings(session=session, fleet_id=fleet_id, limit=limit,
                                         offset=offset)
        return BuildingsPage(total=fleet.n_buildings, buildings=[
            {
                "position": r.position,
                "building_id": r.building_id,
                **{c: getattr(r, c) for c in FLEET_NUMERIC_COLUMNS},
                # optional: null where the fleet gives none (the organisation's default)
                **{c: getattr(r, c) for c in FLEET_OPTIONAL_COLUMNS},
            }
            for r in rows
        ])


@dataclass(frozen=True, eq=False)
class RunBuildings:
    """A succeeded run's per-building ``record`` and its fleet's comfort band
    ``temp_min_c``, ``temp_max_c`` [°C] per building (None: the fleet was deleted or
    changed since the run)."""

    record: BuildingRecord
    temp_min_c: npt.NDArray[np.float64] | None
    temp_max_c: npt.NDArray[np.float64] | None


def run_buildings(db: Database, run_id: int, organisation_id: int) -> RunBuildings:
    """The organisation's succeeded run's per-building record with its fleet's band; a run
    not (yet) succeeded is a conflict."""
    with db.read() as session:
        run = run_repo.get_run(session=session, run_id=run_id, organisation_id=organisation_id)
        if run is None:
            raise NotFoundError("run", run_id)
        if run.status != RunStatus.SUCCEEDED.value:
            raise ConflictError(
                f"run {run_id} is {run.status}: its building record exists once it has succeeded"
            )
        record = run_repo.get_building_record(session=session, run_id=run_id)
        if record is None:  # pragma: no cover - written with the succeeded status
            raise ConflictError(f"run {run_id} has no stored result")
        lo = hi = None
        if (
            run.fleet_id is not None
            and fleet_repo.get_fleet(session=session, fleet_id=run.fleet_id) is not None
        ):
            fleet = fleet_repo.load_fleet(session=session, fleet_id=run.fleet_id)
            if list(fleet.building_id) == record.building_ids:
                lo, hi = fleet.temp_min_c, fleet.temp_max_c
    return RunBuildings(record=record, temp_min_c=lo, temp_max_c=hi)
