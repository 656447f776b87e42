"""Figure loading: what the figures need, read from storage (through the repositories
only); the figures themselves (``dpflex.figures``) never read the database."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.figures.run import RunFigureInput
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.database import Database
from dpflex.storage.models import ProfileRow, RunRow, RunStatus
from dpflex.storage.records import METRICS, PRIVACY, StoredPrivacy

#: The result's JSON columns the figures read (the arrays come as a BuildingRecord).
RESULT_COLUMNS = ("timeseries", "solver", "manifest_json")


def run_privacy(run: RunRow) -> StoredPrivacy:
    """A run's stored privacy settings (its mechanism, epsilon, the noise scale it drew
    with: :meth:`StoredPrivacy.drawn_scale_kw`)."""
    return PRIVACY.decode(run.privacy)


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
    privacy = run_privacy(run)
    return RunFigureInput(
        timestamps=[str(t) for t in timeseries["timestamp"]],
        timeseries=timeseries,
        temp_indoor_c=temps,
        building_ids=ids,
        temp_min_c=temp_min,
        temp_max_c=temp_max,
        mechanism=privacy.mechanism,
        scale_kw=privacy.drawn_scale_kw(),
        solver=dict(result.solver),
        forecast=json.loads(result.manifest_json).get("forecast"),
        rmse_all_kw=METRICS.decode(run.metrics).rmse_all_kw,
        control=dict(run.control),
    )


def figure_run(db: Database, run_id: int, organisation_id: int) -> RunRow:
    """The organisation's run whose figures are asked for, once it has succeeded
    (ConflictError before: its figures exist once it has)."""
    with db.read() as session:
        run = run_repo.get_run(session=session, run_id=run_id, organisation_id=organisation_id)
    if run is None:
        raise NotFoundError("run", run_id)
    if run.status != RunStatus.SUCCEEDED.value:
        raise ConflictError(f"run {run_id} is {run.status}: its figures exist once it "
                            "has succeeded")
    return run


def figure_input(db: Database, run: RunRow) -> RunFigureInput:
    """The figure input of a succeeded run (:func:`figure_run`)."""
    with db.read() as session:
        data = run_figure_input(session=session, run=run)
    if data is None:  # pragma: no cover - the result is written with the succeeded status
        raise ConflictError(f"run {run.id} has no stored result")
    return data


def figure_profile(db: Database, profile_id: int, organisation_id: int) -> ProfileRow:
    """The organisation's profile whose figure is asked for."""
    with db.read() as session:
        row = profile_repo.get_profile(session=session, profile_id=profile_id,
                                       organisation_id=organisation_id)
    if row is None:
        raise NotFoundError("profile", profile_id)
    return row


def profile_series(db: Database, profile_id: int
                   ) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """A profile's series as its figure draws them: the step starts, ``pv_kw`` [kW],
    ``temp_outdoor_c`` [°C], ``ghi_w_m2`` [W/m²] and the base load [kW] (None without);
    a profile deleted meanwhile is not found."""
    try:
        with db.read() as session:
            return profile_repo.load_profile_series(session=session, profile_id=profile_id)
    except LookupError:  # deleted meanwhile
        raise NotFoundError("profile", profile_id) from None


@dataclass(frozen=True)
class LiveTracking:
    """A run's tracking so far: its ``status``, its ``steps`` and ``data`` (None: nothing
    tracked yet): ``steps_done``, ``timestamp``, ``reference_kw``, ``fleet_power_kw``,
    ``pv_kw`` and ``run_end``; of a succeeded run, all of its stored time series."""

    status: str
    steps: int
    data: dict[str, Any] | None


def live_tracking(db: Database, run_id: int, organisation_id: int) -> LiveTracking:
    """The tracking of the organisation's run so far (read in one transaction)."""
    with db.read() as session:
        run = run_repo.get_run(session=session, run_id=run_id,
                               organisation_id=organisation_id)
        if run is None:
            raise NotFoundError("run", run_id)
        status, steps = run.status, run.steps
        live = run_repo.live_tracking(run)
        if status == RunStatus.SUCCEEDED.value:  # all of it: the stored time series
            result = run_repo.get_result(session=session, run_id=run_id,
                                         columns=["timeseries"])
            if result is not None:
                ts = result.timeseries
                live = {"steps_done": steps, "timestamp": list(ts["timestamp"]),
                        "run_end": ts["timestamp"][-1],
                        **{k: list(ts[k]) for k in ("reference_kw", "fleet_power_kw",
                                                    "pv_kw")}}
    return LiveTracking(status=status, steps=steps, data=live)
