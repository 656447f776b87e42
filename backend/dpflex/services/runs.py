"""Runs of an organisation: creating one (check the fleet, the profile and the steps,
account the privacy, lock the fleet and profile, check the quotas, store the run with its
audit entry in one transaction, then enqueue it), reading and listing them, their stored
results, cancelling and deleting them (each audited in the change's transaction).

The API's run routes call these; so can anything else that queues runs. Errors are domain
errors (``NotFoundError``, ``ConflictError``, ``InvalidParameterError``,
``QuotaExceededError``); the caller maps them. The services name no routes: the caller
makes links of the ids they return."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, Protocol, TypeAlias

import numpy as np
from sqlalchemy.orm import Session

from dpflex.config import Settings
from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import (
    ConflictError,
    InvalidParameterError,
    NotFoundError,
    PrivacyParameterError,
)
from dpflex.core.privacy import DailyTargetRequest, PrivacySpec, privacy_accounting
from dpflex.core.profile import utc_offset_minutes
from dpflex.core.public_instants import public_instants, steps_per_day_private
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import forecasts as forecast_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import ProfileRow, RunRow, RunStatus
from dpflex.storage.records import ACCOUNTING, CONTROL, METRICS, PRIVACY, StoredPrivacy
from dpflex.storage.runs import BuildingRecord
from dpflex.storage.runs import RunFilter as RunFilter  # what a run list shows

from .audit import Actor, record
from .quotas import check_new_run

log = logging.getLogger(__name__)


class Enqueuer(Protocol):
    """What takes a stored run's id for a worker (``dpflex.worker.queue.RunQueue``)."""

    def enqueue(self, run_id: int) -> None: ...


def stored_privacy(spec: PrivacySpec,
                   location: tuple[float, float] | None = None) -> dict[str, Any]:
    """The privacy settings as a run row stores them (with what they imply): a calibrated
    spec's ``noise_scale_kw`` and ``daily_target``, and the PV source's ``location``
    (public instants) when it has one."""
    return PRIVACY.encode(StoredPrivacy.of(spec, location))


def source_sensitivity_kw(db: Database, *, organisation_id: int, profile_id: int
                          ) -> float | None:
    """The sensitivity Delta Q [kW] of the profile's PV source: a run's
    ``privacy.sensitivity_kw`` defaults to it (None: no such profile, or its source has
    none yet)."""
    with db.read() as session:
        profile = profile_repo.get_profile(session=session, profile_id=profile_id,
                                           organisation_id=organisation_id)
        if profile is None:
            return None
        source = source_repo.get_source(session=session, source_id=profile.pv_source_id)
        return None if source is None else source.sensitivity_kw


def source_location(db: Database, *, organisation_id: int, profile_id: int
                    ) -> tuple[float, float] | None:
    """(latitude, longitude) [deg] of the profile's PV source, None when it has none."""
    with db.read() as session:
        profile = profile_repo.get_profile(session=session, profile_id=profile_id,
                                           organisation_id=organisation_id)
        if profile is None:
            return None
        source = source_repo.get_source(session=session, source_id=profile.pv_source_id)
        if source is None or source.latitude is None or source.longitude is None:
            return None
        return float(source.latitude), float(source.longitude)


def check_source_sensitivity(session: Session, profile: ProfileRow, privacy: PrivacySpec
                             ) -> None:
    """A run may add more noise than its PV source's Delta Q calls for, never less:
    once the source has a Delta Q, ``privacy.sensitivity_kw`` must be at least it (422)."""
    source = source_repo.get_source(session=session, source_id=profile.pv_source_id)
    if source is None or source.sensitivity_kw is None:
        return
    if privacy.sensitivity_kw < source.sensitivity_kw:
        raise PrivacyParameterError(
            "privacy.sensitivity_kw",
            f"must be at least the sensitivity of PV source {source.name!r}, "
            f"{source.sensitivity_kw:g} kW (set by an admin), got {privacy.sensitivity_kw:g} kW")


def _planned_steps(
    db: Database,
    *,
    organisation_id: int,
    fleet_id: int,
    profile_id: int,
    control: ControlSpec,
    steps: int | None,
) -> tuple[int, float, str]:
    """(steps, t_step_h, start) the run would have: the fleet and profile exist, an
    uploaded forecast is there when asked for, and the steps fit the profile."""
    with db.read() as session:
        profile = profile_repo.get_profile(
            session=session, profile_id=profile_id, organisation_id=organisation_id
        )
        fleet = fleet_repo.get_fleet(
            session=session, fleet_id=fleet_id, organisation_id=organisation_id
        )
        if fleet is None:
            raise NotFoundError("fleet", fleet_id, field="fleet_id")
        if profile is None:
            raise NotFoundError("profile", profile_id, field="profile_id")
        profile_steps, t_step_h, start = profile.steps, profile.t_step_h, profile.start
        if (
            control.forecast == "uploaded"
            and forecast_repo.get_forecast(session=session, profile_id=profile_id) is None
        ):
            raise InvalidParameterError(
                "control.forecast",
                f"'uploaded' needs a forecast stored with profile "
                f"{profile_id}: upload the profile's forecast first",
            )
    run_steps = profile_steps if steps is None else steps
    if not 2 <= run_steps <= profile_steps:
        raise InvalidParameterError(
            "steps",
            f"must be in [2, {profile_steps}] (the profile's steps), got {run_steps}",
        )
    return run_steps, t_step_h, start


def step_starts(start: str, steps: int, t_step_h: float) -> list[datetime]:
    """The instants of a profile's first ``steps`` steps (evenly spaced from ``start``)."""
    first = datetime.fromisoformat(start)
    return [first + timedelta(hours=k * t_step_h) for k in range(steps)]


def resolve_privacy(
    privacy: PrivacySpec | DailyTargetRequest, *, start: str, steps: int, t_step_h: float,
    location: tuple[float, float] | None,
) -> tuple[PrivacySpec, dict[str, Any]]:
    """The run's spec (a daily target calibrated over the private steps per 24 hours at
    the source's ``location``) and its accounting."""
    instants = step_starts(start, steps, t_step_h)
    public = None
    per_day = None
    if location is not None:
        public = public_instants(instants, location[0], location[1], t_step_h=t_step_h)
        per_day = steps_per_day_private(instants, t_step_h, location[0], location[1])
    if isinstance(privacy, DailyTargetRequest):
        spec = privacy.calibrate(per_day if per_day is not None
                                 else steps_per_day_private(instants, t_step_h))
    else:
        spec = privacy
    accounting = privacy_accounting(spec, steps, t_step_h, public=public,
                                    steps_per_day_private=per_day)
    return spec, ACCOUNTING.encode(accounting)


def create_run(  # noqa: PLR0913  keyword-only: the request's specs and ids, the actor and the queue
    *,
    db: Database,
    settings: Settings,
    queue: Enqueuer,
    actor: Actor,
    fleet_id: int,
    profile_id: int,
    privacy: PrivacySpec | DailyTargetRequest,
    control: ControlSpec,
    steps: int | None = None,
    location: tuple[float, float] | None = None,
) -> RunRow:
    """Store a queued run of the actor's organisation and enqueue it.

    Parameters
    ----------
    fleet_id, profile_id : what the run simulates (of ``actor.organisation_id``)
    privacy, control : the validated settings; a daily target is calibrated here, over
        the run's private steps per 24 hours
    steps : control steps [-], None for the whole profile
    location : (latitude, longitude) [deg] of the profile's PV source, or None: with it,
        steps with the sun more than 6 degrees below the horizon are public (released as
        0 without noise, nothing spent); stored with the run's privacy

    Returns
    -------
    The stored run row (queued). A queue that fails is logged, not raised: the row is
    the truth and a worker's reaper enqueues it later.
    """
    org = actor.organisation_id
    run_steps, t_step_h, start = _planned_steps(
        db,
        organisation_id=org,
        fleet_id=fleet_id,
        profile_id=profile_id,
        control=control,
        steps=steps,
    )
    if location is None:
        location = source_location(db, organisation_id=org, profile_id=profile_id)
    spec, accounting = resolve_privacy(privacy, start=start, steps=run_steps,
                                       t_step_h=t_step_h, location=location)
    with db.write() as session:
        fleet_row = fleet_repo.get_fleet(
            session=session, fleet_id=fleet_id, for_update=True, organisation_id=org
        )
        profile_row = profile_repo.get_profile(
            session=session, profile_id=profile_id, for_update=True, organisation_id=org
        )
        if fleet_row is None:
            raise NotFoundError("fleet", fleet_id, field="fleet_id")
        if profile_row is None:
            raise NotFoundError("profile", profile_id, field="profile_id")
        check_source_sensitivity(session, profile_row, spec)
        check_new_run(session, settings, org)
        row = run_repo.create_run(
            session=session,
            fleet=fleet_row,
            profile=profile_row,
            privacy=stored_privacy(spec, location),
            control=CONTROL.encode(control),
            accounting=accounting,
            steps=run_steps,
            now=utcnow(),
        )
        record(
            session,
            actor,
            "run",
            f"run {row.id}",
            {
                "fleet_id": row.fleet_id,
                "profile_id": row.profile_id,
                "steps": run_steps,
                "epsilon": spec.epsilon,
                "mechanism": spec.mechanism,
                **({} if spec.daily_target is None
                   else {"epsilon_per_day": spec.daily_target.epsilon_per_day,
                         "delta": spec.daily_target.delta}),
            },
        )
    try:
        queue.enqueue(row.id)
    except Exception:  # the run row is the truth: a worker's reaper enqueues it later
        log.exception("run %s stored but not enqueued; the reaper will enqueue it", row.id)
    return row


@dataclass(frozen=True)
class RunView:
    """A run as it is shown: its row and its site's UTC offset [min] (its profile's first
    timestamp's; None once the profile was deleted)."""

    row: RunRow
    site_utc_offset_minutes: int | None


RunRecord: TypeAlias = RunRow
"""A stored run as the service answers it (:func:`get_run`, :attr:`RunView.row`)."""


def summary_metrics(row: RunRecord) -> dict[str, Any] | None:
    """The run's metrics once it has them; None while its column holds the tracking so far
    (a running, failed or cancelled run)."""
    summary = METRICS.decode(row.metrics).summary
    return None if summary is None else dict(summary)


def elapsed_s(row: RunRecord) -> float | None:
    """How long the run has run [s, >= 0]: from its start to its end, or to now while it
    runs; None before it started."""
    started = row.started_at
    if started is None:
        return None
    end = row.finished_at or utcnow()
    return max(0.0, (end - started).total_seconds())


def site_offsets(session: Session, rows: Sequence[RunRow]) -> dict[int, int | None]:
    """The site's UTC offset of each run [min], by run id (see :class:`RunView`)."""
    found = profile_repo.starts(session=session, profile_ids=[
        r.profile_id for r in rows if r.profile_id is not None])
    return {r.id: (None if r.profile_id not in found else
                   utc_offset_minutes(found[r.profile_id])) for r in rows}


def get_run(db: Database, organisation_id: int, run_id: int) -> RunRow:
    """The organisation's run (NotFoundError when it has none with this id)."""
    with db.read() as session:
        row = run_repo.get_run(session=session, run_id=run_id, organisation_id=organisation_id)
    if row is None:
        raise NotFoundError("run", run_id)
    return row


def view(db: Database, row: RunRow) -> RunView:
    """The run with its site's UTC offset."""
    with db.read() as session:
        return RunView(row, site_offsets(session, [row])[row.id])


def read_run(db: Database, organisation_id: int, run_id: int) -> RunView:
    return view(db, get_run(db, organisation_id, run_id))


def list_runs(db: Database, where: RunFilter, *, sort: str, descending: bool, limit: int,
              offset: int) -> tuple[list[RunView], int]:
    """One page of the runs matching ``where`` (sorted by ``sort``, one of
    :data:`dpflex.storage.runs.RUN_SORTS`), and how many match on all pages."""
    with db.read() as session:
        rows = run_repo.list_runs(session=session, limit=limit, offset=offset, where=where,
                                  sort=sort, descending=descending)
        total = run_repo.count_runs(session=session, where=where)
        offsets = site_offsets(session, rows)
        return [RunView(r, offsets[r.id]) for r in rows], total


def cancel_run(db: Database, actor: Actor, run_id: int) -> tuple[RunView, str]:
    """Cancel the actor's run: a queued one at once, a running one cooperatively (its
    worker stops before its next step); audited ``cancel``. Returns the run and its status
    right after the request (``running`` while the worker has yet to stop).

    Raises
    ------
    NotFoundError : no such run of the organisation
    ConflictError : the run already succeeded or failed
    """
    with db.write() as session:
        if run_repo.get_run(session=session, run_id=run_id,
                            organisation_id=actor.organisation_id) is None:
            raise NotFoundError("run", run_id)
        status = run_repo.request_cancel(session=session, run_id=run_id, now=utcnow())
        record(session, actor, "cancel", f"run {run_id}", {"status": status})
    return read_run(db, actor.organisation_id, run_id), status


def delete_run(db: Database, actor: Actor, run_id: int) -> None:
    """Delete the actor's finished run and its results (audited ``delete``); a queued or
    running run is refused (ConflictError: cancel it first)."""
    with db.write() as session:
        row = run_repo.get_run(session=session, run_id=run_id,
                               organisation_id=actor.organisation_id)
        if row is None:
            raise NotFoundError("run", run_id)
        if row.status in (RunStatus.QUEUED.value, RunStatus.RUNNING.value):
            raise ConflictError(f"run {run_id} is {row.status}: cancel it first")
        run_repo.delete_run(session=session, run_id=run_id)
        record(session, actor, "delete", f"run {run_id}")


def succeeded_run(db: Database, organisation_id: int, run_id: int) -> RunRow:
    """The organisation's run, once it has succeeded (ConflictError before: its results
    exist once it has)."""
    row = get_run(db, organisation_id, run_id)
    if row.status != RunStatus.SUCCEEDED.value:
        raise ConflictError(f"run {run_id} is {row.status}: its results exist once it has "
                            "succeeded")
    return row


def run_result(db: Database, organisation_id: int, run_id: int, columns: Sequence[str]
               ) -> dict[str, Any]:
    """These columns of a succeeded run's stored result, by name."""
    succeeded_run(db, organisation_id, run_id)
    with db.read() as session:
        result = run_repo.get_result(session=session, run_id=run_id, columns=list(columns))
        if result is None:  # pragma: no cover - written with the succeeded status
            raise ConflictError(f"run {run_id} has no stored result")
        return {c: getattr(result, c) for c in columns}


def building_record(db: Database, organisation_id: int, run_id: int) -> BuildingRecord:
    """A succeeded run's per-building record (each building's unit state and indoor
    temperature at each step)."""
    succeeded_run(db, organisation_id, run_id)
    with db.read() as session:
        record_ = run_repo.get_building_record(session=session, run_id=run_id)
    if record_ is None:  # pragma: no cover - written with the succeeded status
        raise ConflictError(f"run {run_id} has no stored result")
    return record_


@dataclass(frozen=True)
class RecordedForecasts:
    """What the controller of a run was told at each step: the step starts and, per step
    and horizon, ``pv_kw`` [kW], ``temp_outdoor_c`` [°C] and ``ghi_w_m2`` [W/m²] (nan:
    not forecast)."""

    timestamps: list[str]
    pv_kw: np.ndarray
    temp_outdoor_c: np.ndarray
    ghi_w_m2: np.ndarray


def recorded_forecasts(db: Database, organisation_id: int, run_id: int) -> RecordedForecasts:
    """The forecasts a succeeded run recorded (ConflictError for a run stored before
    forecasts were recorded)."""
    result = run_result(db, organisation_id, run_id, ["timeseries", "solver"])
    fc = result["solver"].get("forecasts")
    if fc is None:
        raise ConflictError(f"run {run_id} has no recorded forecasts")
    arrays = {k: np.array([[np.nan if v is None else v for v in row] for row in fc[k]],
                          dtype=np.float64) for k in ("pv_kw", "temp_outdoor_c", "ghi_w_m2")}
    return RecordedForecasts(list(result["timeseries"]["timestamp"]), arrays["pv_kw"],
                             arrays["temp_outdoor_c"], arrays["ghi_w_m2"])
