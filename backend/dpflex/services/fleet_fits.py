"""Fitting a fleet from thermostat telemetry as a job: validate and store it, then (in a
worker) fit every building, store the fleet with its fit report and record the progress.

``POST /api/fleets/fit`` calls :func:`create_fit`; the worker calls :func:`process_fit`
with the job id it is given. Bad input (telemetry, options, a profile that does not exist
or does not cover the telemetry) raises before anything is stored."""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias

from dpflex.config import Settings
from dpflex.core.errors import InvalidParameterError, NotFoundError
from dpflex.core.fit.telemetry import check_profile_covers
from dpflex.core.fit.thermal_fit import FitOptions, fit_fleet
from dpflex.core.physical_ranges import FLEET_RANGES
from dpflex.io.telemetry_csv import read_telemetry_csv
from dpflex.storage import fleet_fits as fit_repo
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import FleetFitRow, RunStatus

from .audit import Actor, record
from .quotas import check_upload

log = logging.getLogger(__name__)

#: The progress is written at most this often [s] (and after the last building).
PROGRESS_EVERY_S = 1.0


FitJob: TypeAlias = FleetFitRow
"""A stored fit job as the service answers it (:func:`create_fit`, :func:`get_fit`)."""


class FitEnqueuer(Protocol):
    """What takes a stored fit job's id for a worker (``RunQueue.enqueue_fit``)."""

    def enqueue_fit(self, fit_id: int) -> None: ...


@dataclass(frozen=True)
class FitRequest:
    """What ``POST /api/fleets/fit`` was given."""

    data: bytes
    file_name: str | None
    name: str
    profile_id: int
    hvac_power_kw: float | None = None
    cop: float | None = None
    include_all: bool = False


def _options(req: FitRequest) -> FitOptions:
    for field, value in (("hvac_power_kw", req.hvac_power_kw), ("cop", req.cop)):
        if value is not None and not FLEET_RANGES[field].contains(value):
            raise InvalidParameterError(field, f"must be {FLEET_RANGES[field].words()},"
                                        f" got {value!r}")
    return FitOptions(hvac_power_kw=req.hvac_power_kw, cop=req.cop,
                      include_all=req.include_all)


def create_fit(*, db: Database, settings: Settings, queue: FitEnqueuer, actor: Actor,
               req: FitRequest) -> FleetFitRow:
    """Validate the telemetry and options against the stored profile, store a queued
    job and enqueue it (a queue that fails is logged: the row is the truth)."""
    options = _options(req)
    buildings = read_telemetry_csv(req.data, file_name=req.file_name or "telemetry CSV")
    if options.hvac_power_kw is None:
        lacking = [b.building_id for b in buildings if b.hvac_power_kw is None]
        if lacking:
            raise InvalidParameterError(
                "hvac_power_kw", f"building '{lacking[0]}' has no hvac_power_kw column and"
                " no hvac_power_kw option was given: the electric power is not in the"
                " temperatures")
    org = actor.organisation_id
    with db.read() as session:
        if profile_repo.get_profile(session=session, profile_id=req.profile_id,
                                    organisation_id=org) is None:
            raise NotFoundError("profile", req.profile_id, field="profile_id")
        profile = profile_repo.load_profile(session=session, profile_id=req.profile_id)
    for b in buildings:
        check_profile_covers(profile, b)
    with db.write() as session:
        check_upload(session, settings, org, new_bytes=len(req.data), buildings=len(buildings))
        row = fit_repo.create_fit(
            session=session, organisation_id=org, name=req.name, file_name=req.file_name,
            sha256=hashlib.sha256(req.data).hexdigest(), telemetry=req.data,
            profile_id=req.profile_id, buildings=len(buildings), now=utcnow(),
            options={"hvac_power_kw": options.hvac_power_kw, "cop": options.cop,
                     "include_all": options.include_all})
        record(session, actor, "upload", f"fleet fit {row.id}",
               {"name": req.name, "buildings": len(buildings), "bytes": len(req.data),
                "profile_id": req.profile_id})
    try:
        queue.enqueue_fit(row.id)
    except Exception:
        log.exception("fleet fit %s stored but not enqueued", row.id)
    return row


class FitLeaseLost(Exception):
    """The fit's lease was lost (the reaper judged its worker dead): stop, write nothing."""


class _FitLease:
    """The lease of one fit: a heartbeat thread renews it every ``heartbeat_s`` while the
    fit computes; :meth:`check` raises :class:`FitLeaseLost` once a renewal found it gone.
    """

    def __init__(self, db: Database, fit_id: int, owner: str, lease_s: float,
                 heartbeat_s: float) -> None:
        self.db, self.fit_id, self.owner = db, fit_id, owner
        self.lease_s, self.heartbeat_s = lease_s, max(heartbeat_s, MIN_HEARTBEAT_S)
        self.lost = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True,
                                        name=f"dpflex-fit-heartbeat-{fit_id}")

    def __enter__(self) -> _FitLease:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join(timeout=self.lease_s)

    def _loop(self) -> None:
        while not self._done.wait(self.heartbeat_s):
            try:
                with self.db.write() as session:
                    ok = fit_repo.renew_lease(session=session, fit_id=self.fit_id,
                                              owner=self.owner, now=utcnow(),
                                              lease_s=self.lease_s)
            except Exception:  # a database outage: keep trying; the lease may expire
                log.warning("fleet fit %s: heartbeat failed", self.fit_id, exc_info=True)
                continue
            if not ok:
                log.warning("fleet fit %s: lease lost", self.fit_id)
                self.lost.set()
                return

    def check(self) -> None:
        if self.lost.is_set():
            raise FitLeaseLost(f"fleet fit {self.fit_id}: lease lost")


#: The heartbeat renews a fit's lease at most this often [s].
MIN_HEARTBEAT_S = 0.05


def process_fit(*, db: Database, fit_id: int, owner: str, lease_s: float,
                heartbeat_s: float) -> str:
    """Run a queued fit job: claim it under ``owner``'s lease (renewed every
    ``heartbeat_s`` by a heartbeat thread, so a worker that dies leaves a lease that
    expires and the reaper re-queues or fails the fit), fit, store the fleet (usable
    buildings, or all with ``include_all``) with the report in its provenance, and
    record the end. Returns the status written, ``skipped`` (not claimed) or ``lost``
    (the lease was lost: nothing written)."""
    with db.write() as session:
        if not fit_repo.claim_fit(session=session, fit_id=fit_id, owner=owner, now=utcnow(),
                                  lease_s=lease_s):
            return "skipped"
        row = fit_repo.get_fit(session=session, fit_id=fit_id)
        assert row is not None
        data, profile_id, options = row.telemetry, row.profile_id, dict(row.options)
        org, name, sha256, file_name = row.organisation_id, row.name, row.sha256, row.file_name
    with _FitLease(db, fit_id, owner, lease_s, heartbeat_s) as lease:
        return _fit_and_store(db, lease, fit_id, data, profile_id, options, org, name,
                              sha256, file_name)


def _fit_and_store(  # noqa: PLR0913  the claimed job's columns
        db: Database, lease: _FitLease, fit_id: int, data: bytes | None,
        profile_id: int | None, options: dict[str, Any], org: int, name: str, sha256: str,
        file_name: str | None) -> str:
    owner = lease.owner
    try:
        if data is None or profile_id is None:
            raise InvalidParameterError("profile_id", "the profile was deleted before the fit")
        with db.read() as session:
            profile = profile_repo.load_profile(session=session, profile_id=profile_id)
        buildings = read_telemetry_csv(data, file_name=file_name or "telemetry CSV")
        last = [0.0]

        def progress(done: int, total: int) -> None:
            lease.check()
            now = time.monotonic()
            if done == total or now - last[0] >= PROGRESS_EVERY_S:
                last[0] = now
                with db.write() as s:
                    fit_repo.set_progress(session=s, fit_id=fit_id, done=done)

        result = fit_fleet(buildings, profile, FitOptions(**options), progress)
        report = result.report()
        report["profile_id"] = profile_id
        fleet_id = None
        lease.check()
        with db.write() as session:
            if fit_repo.renew_lease(session=session, fit_id=fit_id, owner=owner,
                                    now=utcnow(), lease_s=lease.lease_s) is False:
                raise FitLeaseLost(f"fleet fit {fit_id}: lease lost before the fleet was "
                                   "stored")
            if result.fleet is not None:
                fleet = fleet_repo.create_fleet(
                    session=session, organisation_id=org, name=name, fleet=result.fleet,
                    sha256=sha256, now=utcnow(), file_name=file_name,
                    provenance={"fleet_fit_id": fit_id,
                                "fit_report": result.report(with_series=False)
                                | {"profile_id": profile_id}})
                fleet_id = fleet.id
            fit_repo.finish_fit(session=session, fit_id=fit_id,
                                status=RunStatus.SUCCEEDED.value, now=utcnow(), owner=owner,
                                report=report, fleet_id=fleet_id)
        return RunStatus.SUCCEEDED.value
    except FitLeaseLost:
        log.warning("fleet fit %s: lease lost; nothing written", fit_id)
        return "lost"
    except Exception as err:
        log.exception("fleet fit %s failed", fit_id)
        with db.write() as session:
            ok = fit_repo.finish_fit(session=session, fit_id=fit_id,
                                     status=RunStatus.FAILED.value, now=utcnow(), owner=owner,
                                     error={"error": type(err).__name__,
                                            "detail": str(err) or repr(err)})
        return RunStatus.FAILED.value if ok else "lost"


def get_fit(db: Database, organisation_id: int, fit_id: int) -> FleetFitRow:
    """The organisation's fit job (NotFoundError when it has none with this id)."""
    with db.read() as session:
        row = fit_repo.get_fit(session=session, fit_id=fit_id,
                               organisation_id=organisation_id)
    if row is None:
        raise NotFoundError("fleet fit", fit_id)
    return row
