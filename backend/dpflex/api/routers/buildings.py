"""Buildings: a fleet's buildings table (paged), and per run which buildings left their
comfort band (when, by how much) and one building's trace. Private data (docs/privacy.md):
signed-in callers of the run's organisation only, like every run route."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse

from dpflex.core.band_violations import band_violations
from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.figures.building import building_trace_figure
from dpflex.io.fleet_csv import BUILDING_ID_MAX_CHARS, BUILDING_ID_PATTERN
from dpflex.services import buildings as service

from ..auth.dependencies import Reader
from ..deps import DbDep, FleetId, RunId
from ..schemas import ERROR_RESPONSES

router = APIRouter(prefix="/api", tags=["buildings"])

#: units of the buildings table's columns (docs/model.md, Thermal model)
BUILDING_UNITS = {
    "thermal_resistance_c_per_kw": "°C/kW",
    "thermal_capacitance_kwh_per_c": "kWh/°C",
    "hvac_power_kw": "kW",
    "cop": "-",
    "solar_aperture_m2": "m²",
    "internal_gain_kw": "kW",
    "temp_min_c": "°C",
    "temp_max_c": "°C",
    "temp_setpoint_c": "°C",
    "temp_initial_c": "°C",
    "min_on_minutes": "min",
    "min_off_minutes": "min",
    "hvac_on_initial": "0/1",
    "spell_initial_minutes": "min",
    "max_starts_per_hour": "1/h",
}
MAX_PAGE = 1000
Limit = Annotated[int, Query(ge=1, le=MAX_PAGE, description="rows per page")]
Offset = Annotated[int, Query(ge=0, le=10_000_000, description="rows to skip")]
BuildingIdPath = Annotated[
    str,
    Path(
        min_length=1,
        max_length=BUILDING_ID_MAX_CHARS,
        pattern=f"^{BUILDING_ID_PATTERN}$",
        description="a building_id of the run's fleet",
    ),
]


@router.get(
    "/fleets/{fleet_id}/buildings",
    responses=ERROR_RESPONSES,
    summary="The fleet's buildings (thermal parameters, band, HVAC power), paged",
)
def get_fleet_buildings(
    fleet_id: FleetId, principal: Reader, db: DbDep, limit: Limit = 50, offset: Offset = 0
) -> JSONResponse:
    page = service.fleet_buildings(db, fleet_id, principal.organisation_id, limit=limit,
                                   offset=offset)
    return JSONResponse(
        {
            "fleet_id": fleet_id,
            "total": page.total,
            "limit": limit,
            "offset": offset,
            "units": BUILDING_UNITS,
            "buildings": page.buildings,
        }
    )


def step_hours(timestamps: list[str]) -> float:
    """The run's step length [h], from its first two step starts."""
    first, second = (datetime.fromisoformat(t) for t in timestamps[:2])
    return (second - first).total_seconds() / 3600.0


@router.get(
    "/runs/{run_id}/violations",
    responses=ERROR_RESPONSES,
    summary="Which buildings left their comfort band, when and by how much [°C, °C·h]",
)
def get_run_violations(
    run_id: RunId,
    principal: Reader,
    db: DbDep,
    limit: Limit = 50,
    offset: Offset = 0,
    show: Annotated[
        Literal["outside", "all"],
        Query(description="outside: only buildings that left their band; all: every building"),
    ] = "outside",
) -> JSONResponse:
    got = service.run_buildings(db, run_id, principal.organisation_id)
    record, lo, hi = got.record, got.temp_min_c, got.temp_max_c
    if lo is None or hi is None:
        raise ConflictError(
            f"run {run_id}'s fleet was deleted (or changed): its comfort bands are unknown"
        )
    t_step_h = step_hours(record.timestamps)
    v = band_violations(record.temp_indoor_c, lo, hi, t_step_h)
    # worst first: degree-hours, then the largest excess, then fleet order
    worst = np.maximum(v.max_above_c, v.max_below_c)
    order = np.lexsort((np.arange(len(worst)), -worst, -v.violation_degh))
    if show == "outside":
        order = order[v.steps_outside[order] > 0]
    ts = record.timestamps

    def item(j: int) -> dict[str, Any]:
        return {
            "position": j,
            "building_id": record.building_ids[j],
            "temp_min_c": float(lo[j]),
            "temp_max_c": float(hi[j]),
            "steps_outside": int(v.steps_outside[j]),
            "steps_above": int(v.steps_above[j]),
            "steps_below": int(v.steps_below[j]),
            "first_outside": ts[v.first_step[j]] if v.first_step[j] >= 0 else None,
            "last_outside": ts[v.last_step[j]] if v.last_step[j] >= 0 else None,
            "max_above_c": float(v.max_above_c[j]),
            "max_below_c": float(v.max_below_c[j]),
            "violation_degh": float(v.violation_degh[j]),
        }

    return JSONResponse(
        {
            "run_id": run_id,
            "t_step_h": t_step_h,
            "steps": len(ts),
            "buildings": int(len(record.building_ids)),
            "buildings_outside": int((v.steps_outside > 0).sum()),
            "violation_degh_total": float(v.violation_degh.sum()),
            "total": int(len(order)),
            "limit": limit,
            "offset": offset,
            "measured_on": "indoor temperature at the start of each step (as buildings.csv)",
            "rows": [item(int(j)) for j in order[offset : offset + limit]],
        }
    )


@router.get(
    "/runs/{run_id}/buildings/{building_id}/trace",
    responses=ERROR_RESPONSES,
    summary="One building of a run: indoor temperature against its band, HVAC on/off",
)
def get_building_trace(
    run_id: RunId, building_id: BuildingIdPath, principal: Reader, db: DbDep
) -> JSONResponse:
    got = service.run_buildings(db, run_id, principal.organisation_id)
    record, lo, hi = got.record, got.temp_min_c, got.temp_max_c
    try:
        j = record.building_ids.index(building_id)
    except ValueError:
        raise NotFoundError("building", building_id) from None
    temps = record.temp_indoor_c[:, j]
    on = record.hvac_on[:, j]
    band = (None, None) if lo is None or hi is None else (float(lo[j]), float(hi[j]))
    return JSONResponse(
        {
            "run_id": run_id,
            "building_id": building_id,
            "position": j,
            "temp_min_c": band[0],
            "temp_max_c": band[1],
            "timestamp": record.timestamps,
            "temp_indoor_c": [float(t) for t in temps],
            "hvac_on": [int(u) for u in on],
            "figure": building_trace_figure(record.timestamps, building_id, temps, on, *band),
        }
    )
