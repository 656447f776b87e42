"""/api/templates: example fleet and profile CSV files to start from (download, edit,
upload). Both read back through the same validation as any upload."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from dpflex.core.fleet import FLEET_COLUMNS, FLEET_NUMERIC_COLUMNS
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io._csv import write_csv

from ..auth.dependencies import Reader

router = APIRouter(prefix="/api/templates", tags=["templates"])

TEMPLATE_BUILDINGS = 5
_CSV: dict[int | str, dict[str, Any]] = {200: {"content": {"text/csv": {}}}}


@lru_cache(maxsize=1)
def fleet_template_csv() -> str:
    """Five buildings drawn around typical residential values (rounded for reading)."""
    fleet = generate_fleet(TEMPLATE_BUILDINGS, seed=1)
    columns = [getattr(fleet, c).tolist() for c in FLEET_NUMERIC_COLUMNS]
    rows = [
        [bid, *(str(round(col[j], 3)) for col in columns)]
        for j, bid in enumerate(fleet.building_id)
    ]
    return write_csv(FLEET_COLUMNS, rows)


@lru_cache(maxsize=1)
def profile_template_csv() -> str:
    """One measured July day at 60-minute steps for a 5-building fleet (pvanalytics PV,
    pvlib TMY weather; see dpflex.scenarios.measured), rounded for reading."""
    from dpflex.scenarios.measured import measured_profile

    profile = measured_profile(days=1, t_step_min=60, n_buildings=TEMPLATE_BUILDINGS,
                               start="07-11").profile
    rows = [
        [t.isoformat(), str(round(float(p), 3)), str(round(float(temp), 2)),
         str(round(float(g), 1))]
        for t, p, temp, g in zip(profile.timestamp, profile.pv_kw, profile.temp_outdoor_c,
                                 profile.ghi_w_m2, strict=True)
    ]
    return write_csv(["timestamp", "pv_kw", "temp_outdoor_c", "ghi_w_m2"], rows)


def _attachment(text: str, name: str) -> PlainTextResponse:
    return PlainTextResponse(text, media_type="text/csv",
                             headers={"content-disposition": f'attachment; filename="{name}"'})


@router.get("/fleet.csv", response_class=PlainTextResponse, responses=_CSV,
            summary="A fleet CSV template (5 typical buildings)")
def get_fleet_template(principal: Reader) -> PlainTextResponse:
    return _attachment(fleet_template_csv(), "fleet_template.csv")


@router.get("/profile.csv", response_class=PlainTextResponse, responses=_CSV,
            summary="A profile CSV template (one measured July day, hourly)")
def get_profile_template(principal: Reader) -> PlainTextResponse:
    return _attachment(profile_template_csv(), "profile_template.csv")
