"""Creating a run: check the fleet, the profile and the steps, account the privacy,
lock the fleet and profile, check the quotas, store the run with its audit entry in one
transaction, then enqueue it.

The API's ``POST /api/runs`` calls :func:`create_run`; so can anything else that queues
runs. Errors are domain errors (``NotFoundError``, ``InvalidParameterError``,
``QuotaExceededError``); the caller maps them."""

from __future__ import annotations

import logging
from datetime import datetime, timedelta
from typing import Any, Protocol

from sqlalchemy.orm import Session

from dpflex.config import Settings
from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import InvalidParameterError, NotFoundError, PrivacyParameterError
from dpflex.core.privacy import DailyTargetRequest, PrivacySpec, privacy_accounting, spec_record
from dpflex.core.public_instants import public_instants, steps_per_day_private
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import forecasts as forecast_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import ProfileRow, RunRow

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
    record = spec_record(spec)
    record["location"] = None if location is None else {
        "latitude": float(location[0]), "longitude": float(location[1])}
    return record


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
                f"{profile_id}: POST /api/profiles/{profile_id}/forecast first",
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
                                    steps_per_day_private=per_day).as_dict()
    return spec, accounting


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
            control=control.as_dict(),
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
