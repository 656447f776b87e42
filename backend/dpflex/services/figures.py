"""Figure loading: what the figures need, read from storage (through the repositories
only); the figures themselves (``dpflex.figures``) never read the database."""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy.orm import Session

from dpflex.core.privacy import PrivacySpec
from dpflex.figures.run import RunFigureInput
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.models import RunRow

#: The result's JSON columns the figures read (the arrays come as a BuildingRecord).
RESULT_COLUMNS = ("timeseries", "solver", "manifest_json")


def stored_scale_kw(privacy: dict[str, Any]) -> float:
    """The noise scale [kW] of a run's stored privacy settings (recomputed from epsilon
    and sensitivity when the stored record does not carry it)."""
    if privacy.get("scale_kw") is not None:
        return float(privacy["scale_kw"])
    return PrivacySpec(mechanism=privacy.get("mechanism", "laplace"),
                       epsilon=privacy["epsilon"], sensitivity_kw=privacy["sensitivity_kw"],
                       delta=privacy.get("delta")).scale_kw


def run_figure_input(*, session: Session, run: RunRow) -> RunFigureInput | None:
    """The figure input of a succeeded run; None when it has no stored result.

    The comfort band comes from the run's fleet when it still exists and holds the
    same buildings (a deleted fleet leaves the temperatures without a band).
    """
    record = run_repo.get_building_record(session=session, run_id=run.id)
    result = run_repo.get_result(session=session, run_id=run.id, columns=RESULT_COLUMNS)
    if record is None or result is None:
        return None
    temps, ids = record.temp_indoor_c, record.building_ids
    temp_min = temp_max = None
    if run.fleet_id is not None and fleet_repo.get_fleet(session=session,
                                                         fleet_id=run.fleet_id) is not None:
        fleet = fleet_repo.load_fleet(session=session, fleet_id=run.fleet_id)
        if list(fleet.building_id) == ids:
            temp_min, temp_max = fleet.temp_min_c, fleet.temp_max_c
    timeseries: dict[str, Any] = dict(result.timeseries)
    privacy = dict(run.privacy)
    return RunFigureInput(
        timestamps=[str(t) for t in timeseries["timestamp"]],
        timeseries=timeseries,
        temp_indoor_c=temps,
        building_ids=ids,
        temp_min_c=temp_min,
        temp_max_c=temp_max,
        mechanism=str(privacy.get("mechanism", "laplace")),
        scale_kw=stored_scale_kw(privacy),
        solver=dict(result.solver),
        forecast=json.loads(result.manifest_json).get("forecast"),
        rmse_all_kw=(run.metrics or {}).get("rmse_all_kw"),
        control=dict(run.control),
    )
