"""Creating a run: check the fleet, the profile and the steps, account the privacy,
lock the fleet and profile, check the quotas, store the run with its audit entry in one
transaction, then enqueue it.

The API's ``POST /api/runs`` calls :func:`create_run`; so can anything else that queues
runs. Errors are domain errors (``NotFoundError``, ``InvalidParameterError``,
``QuotaExceededError``); the caller maps them."""

from __future__ import annotations

import logging
from typing import Any, Protocol

from sqlalchemy.orm import Session

from dpflex.config import Settings
from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import InvalidParameterError, NotFoundError, PrivacyParameterError
from dpflex.core.privacy import PrivacySpec, privacy_accounting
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


def stored_privacy(spec: PrivacySpec) -> dict[str, Any]:
    """The privacy settings as a run row stores them (with what they imply)."""
    return {
        "mechanism": spec.mechanism,
        "epsilon": spec.epsilon,
        "sensitivity_kw": spec.sensitivity_kw,
        "delta": spec.delta,
        "seed": spec.seed,
        "seeded": spec.seeded,
        "scale_kw": spec.scale_kw,
        "library": spec.library,
    }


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
) -> tuple[int, float]:
    """(steps, t_step_h) the run would have: the fleet and profile exist, an uploaded
    forecast is there when asked for, and the steps fit the profile."""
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
        profile_steps, t_step_h = profile.steps, profile.t_step_h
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
    return run_steps, t_step_h


def create_run(  # noqa: PLR0913  keyword-only: the request's specs and ids, the actor and the queue
    *,
    db: Database,
    settings: Settings,
    queue: Enqueuer,
    actor: Actor,
    fleet_id: int,
    profile_id: int,
    privacy: PrivacySpec,
    control: ControlSpec,
    steps: int | None = None,
) -> RunRow:
    """Store a queued run of the actor's organisation and enqueue it.

    Parameters
    ----------
    fleet_id, profile_id : what the run simulates (of ``actor.organisation_id``)
    privacy, control : the validated settings
    steps : control steps [-], None for the whole profile

    Returns
    -------
    The stored run row (queued). A queue that fails is logged, not raised: the row is
    the truth and a worker's reaper enqueues it later.
    """
    org = actor.organisation_id
    run_steps, t_step_h = _planned_steps(
        db,
        organisation_id=org,
        fleet_id=fleet_id,
        profile_id=profile_id,
        control=control,
        steps=steps,
    )
    accounting = privacy_accounting(privacy, run_steps, t_step_h).as_dict()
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
        check_source_sensitivity(session, profile_row, privacy)
        check_new_run(session, settings, org)
        row = run_repo.create_run(
            session=session,
            fleet=fleet_row,
            profile=profile_row,
            privacy=stored_privacy(privacy),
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
                "epsilon": privacy.epsilon,
                "mechanism": privacy.mechanism,
            },
        )
    try:
        queue.enqueue(row.id)
    except Exception:  # the run row is the truth: a worker's reaper enqueues it later
        log.exception("run %s stored but not enqueued; the reaper will enqueue it", row.id)
    return row
