"""Uploaded datasets (fleets, profiles, a profile's forecast) as one path: read the file
through the format's reader (the CLI's readers: docs/formats.md), check the quotas, store
it with its audit entry in one transaction, and say which stored dataset of the
organisation already holds the same content.

"The same content" is judged on the parsed rows (:mod:`dpflex.core.content_digest`), not
on the bytes: the same fleet saved again with CRLF line endings, its columns in another
order or its numbers written differently is found. Reading one is for its organisation
only (NotFoundError otherwise). Deleting a fleet or a profile (or a profile's forecast)
is refused while a queued or running run uses it.

Errors are domain errors (``NotFoundError``, ``ConflictError``, the readers'
``InputFileError``, ``QuotaExceededError``); the caller maps them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Generic, TypeAlias, TypeVar

from sqlalchemy.orm import Session

from dpflex.config import Settings
from dpflex.core.content_digest import fleet_digest, profile_digest
from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.core.fleet import Fleet
from dpflex.core.forecast.uploaded import UploadedForecast
from dpflex.core.profile import Profile
from dpflex.io._csv import CsvTable
from dpflex.io.fleet_csv import read_fleet_csv
from dpflex.io.forecast_csv import read_forecast_csv
from dpflex.io.profile_csv import read_profile_csv
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import forecasts as forecast_repo
from dpflex.storage import live_sessions as live_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import FleetRow, ProfileForecastRow, ProfileRow

from .audit import Actor, record
from .quotas import check_upload

Row = TypeVar("Row", FleetRow, ProfileRow)
FleetRecord: TypeAlias = FleetRow
"""A stored fleet as the service answers it (:func:`get_fleet`, :attr:`Stored.row`)."""
ProfileRecord: TypeAlias = ProfileRow
"""A stored profile as the service answers it (:func:`get_profile`, :attr:`Stored.row`)."""


@dataclass(frozen=True)
class UploadedFile:
    """What an upload carried: its display ``name``, the bytes of the file (what quotas
    count and ``sha256`` hashes), the ``file_name`` error messages use (None: the reader's
    default), and, for rows that came as JSON, the ``table`` the reader takes as it is."""

    name: str
    data: bytes
    file_name: str | None
    table: CsvTable | None = None

    @property
    def source(self) -> bytes | CsvTable:
        return self.data if self.table is None else self.table

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


@dataclass(frozen=True)
class Duplicate:
    """The organisation's oldest stored dataset with the same content."""

    id: int
    name: str


@dataclass(frozen=True)
class Stored(Generic[Row]):
    """A dataset just stored, and the one that already held its content (or None)."""

    row: Row
    duplicate_of: Duplicate | None


def _first_same(candidates: Sequence[Row], sha256: str, digest: str,
                load_digest: Callable[[Row], str]) -> Duplicate | None:
    """The first of ``candidates`` stored from the same bytes or holding the same parsed
    content."""
    for row in candidates:
        if row.sha256 == sha256 or load_digest(row) == digest:
            return Duplicate(id=row.id, name=row.name)
    return None


def same_fleet(session: Session, organisation_id: int, fleet: Fleet, sha256: str
               ) -> Duplicate | None:
    """The organisation's oldest fleet with the buildings of ``fleet`` (None: none)."""
    candidates = fleet_repo.fleets_like(
        session=session, organisation_id=organisation_id, n_buildings=fleet.size,
        hvac_power_total_kw=float(fleet.hvac_power_kw.sum()))
    return _first_same(candidates, sha256, fleet_digest(fleet), lambda row: fleet_digest(
        fleet_repo.load_fleet(session=session, fleet_id=row.id)))


def same_profile(session: Session, organisation_id: int, profile: Profile, sha256: str
                 ) -> Duplicate | None:
    """The organisation's oldest profile with the points of ``profile`` (None: none)."""
    candidates = profile_repo.profiles_like(session=session, organisation_id=organisation_id,
                                            profile=profile)
    return _first_same(candidates, sha256, profile_digest(profile), lambda row: profile_digest(
        profile_repo.load_profile(session=session, profile_id=row.id)))


def store_fleet(db: Database, settings: Settings, actor: Actor, upload: UploadedFile
                ) -> Stored[FleetRow]:
    """Read and store a fleet of the actor's organisation (audited ``upload``)."""
    fleet = read_fleet_csv(upload.source, file_name=upload.file_name)
    org = actor.organisation_id
    with db.write() as session:
        check_upload(session, settings, org, new_bytes=len(upload.data), buildings=fleet.size)
        same = same_fleet(session, org, fleet, upload.sha256)
        row = fleet_repo.create_fleet(
            session=session, organisation_id=org, stored_bytes=len(upload.data),
            name=upload.name, fleet=fleet, sha256=upload.sha256, now=utcnow(),
            file_name=upload.file_name)
        record(session, actor, "upload", f"fleet {row.id}",
               {"name": row.name, "buildings": row.n_buildings, "bytes": len(upload.data)})
        return Stored(row, same)


def store_profile(db: Database, settings: Settings, actor: Actor, upload: UploadedFile,
                  pv_source_id: int | None = None) -> Stored[ProfileRow]:
    """Read and store a profile of the actor's organisation on its PV source
    ``pv_source_id`` (None: the organisation's default source), audited ``upload``."""
    profile = read_profile_csv(upload.source, file_name=upload.file_name)
    org = actor.organisation_id
    with db.write() as session:
        if pv_source_id is not None and source_repo.get_source(
                session=session, source_id=pv_source_id, organisation_id=org) is None:
            raise NotFoundError("pv_source", pv_source_id, field="pv_source_id")
        check_upload(session, settings, org, new_bytes=len(upload.data))
        same = same_profile(session, org, profile, upload.sha256)
        row = profile_repo.create_profile(
            session=session, organisation_id=org, stored_bytes=len(upload.data),
            name=upload.name, profile=profile, sha256=upload.sha256, now=utcnow(),
            file_name=upload.file_name, pv_source_id=pv_source_id)
        record(session, actor, "upload", f"profile {row.id}",
               {"name": row.name, "steps": row.steps, "bytes": len(upload.data),
                "pv_source_id": row.pv_source_id})
        return Stored(row, same)


def store_forecast(db: Database, settings: Settings, actor: Actor, profile_id: int,
                   upload: UploadedFile) -> ProfileForecastRow:
    """Read the forecast of the actor's profile ``profile_id`` against the profile's
    steps and store it, replacing the one it had (audited ``upload``)."""
    org = actor.organisation_id
    with db.read() as session:
        _profile_row(session, profile_id, org)
        profile = profile_repo.load_profile(session=session, profile_id=profile_id)
    forecast: UploadedForecast = read_forecast_csv(upload.source, profile=profile,
                                                   file_name=upload.file_name)
    with db.write() as session:
        _profile_row(session, profile_id, org, for_update=True)
        replaced = forecast_repo.get_forecast(session=session, profile_id=profile_id)
        check_upload(session, settings, org,
                     new_bytes=len(upload.data) - (len(replaced.data) if replaced else 0))
        record(session, actor, "upload", f"forecast of profile {profile_id}")
        return forecast_repo.put_forecast(
            session=session, profile_id=profile_id, forecast=forecast, sha256=upload.sha256,
            file_name=upload.file_name, now=utcnow())


def _profile_row(session: Session, profile_id: int, organisation_id: int, *,
                 for_update: bool = False) -> ProfileRow:
    row = profile_repo.get_profile(session=session, profile_id=profile_id,
                                   for_update=for_update, organisation_id=organisation_id)
    if row is None:
        raise NotFoundError("profile", profile_id)
    return row


def _refuse_while_used(kind: str, dataset_id: int, active: Sequence[int]) -> None:
    if active:
        raise ConflictError(
            f"{kind} {dataset_id} is used by queued or running run(s) "
            f"{', '.join(map(str, active))}: cancel them or wait until they finish")


def lock_idle_profile(session: Session, profile_id: int, organisation_id: int) -> ProfileRow:
    """Lock the organisation's profile for a change: NotFoundError if it is not theirs,
    ConflictError while a queued or running run uses it."""
    row = _profile_row(session, profile_id, organisation_id, for_update=True)
    _refuse_while_used("profile", profile_id,
                       run_repo.active_run_ids(session=session, profile_id=profile_id))
    return row


def delete_fleet(db: Database, actor: Actor, fleet_id: int) -> None:
    """Delete the actor's fleet (audited ``delete``); refused while a run uses it or a
    live session operates it."""
    with db.write() as session:
        if fleet_repo.get_fleet(session=session, fleet_id=fleet_id, for_update=True,
                                organisation_id=actor.organisation_id) is None:
            raise NotFoundError("fleet", fleet_id)
        _refuse_while_used("fleet", fleet_id,
                           run_repo.active_run_ids(session=session, fleet_id=fleet_id))
        live = live_repo.active_session_ids_of_fleet(session=session, fleet_id=fleet_id)
        if live:
            raise ConflictError(
                f"fleet {fleet_id} is operated by live session(s) "
                f"{', '.join(map(str, live))}: stop them first")
        fleet_repo.delete_fleet(session=session, fleet_id=fleet_id)
        record(session, actor, "delete", f"fleet {fleet_id}")


def delete_profile(db: Database, actor: Actor, profile_id: int) -> None:
    """Delete the actor's profile and its forecast (audited ``delete``); refused while a
    run uses it."""
    with db.write() as session:
        lock_idle_profile(session, profile_id, actor.organisation_id)
        profile_repo.delete_profile(session=session, profile_id=profile_id)
        record(session, actor, "delete", f"profile {profile_id}")


def delete_forecast(db: Database, actor: Actor, profile_id: int) -> None:
    """Delete the forecast of the actor's profile (audited ``delete``); refused while a
    run uses the profile."""
    with db.write() as session:
        lock_idle_profile(session, profile_id, actor.organisation_id)
        if not forecast_repo.delete_forecast(session=session, profile_id=profile_id):
            raise NotFoundError("forecast of profile", profile_id)
        record(session, actor, "delete", f"forecast of profile {profile_id}")


def get_fleet(db: Database, organisation_id: int, fleet_id: int) -> FleetRow:
    """The organisation's fleet (NotFoundError when it has none with this id)."""
    with db.read() as session:
        row = fleet_repo.get_fleet(session=session, fleet_id=fleet_id,
                                   organisation_id=organisation_id)
    if row is None:
        raise NotFoundError("fleet", fleet_id)
    return row


def list_fleets(db: Database, organisation_id: int, *, limit: int, offset: int
                ) -> list[FleetRow]:
    """The organisation's fleets, newest first."""
    with db.read() as session:
        return fleet_repo.list_fleets(session=session, organisation_id=organisation_id,
                                      limit=limit, offset=offset)


def load_fleet(db: Database, organisation_id: int, fleet_id: int) -> Fleet:
    """The buildings of the organisation's fleet, as uploaded (bit-identical values)."""
    with db.read() as session:
        if fleet_repo.get_fleet(session=session, fleet_id=fleet_id,
                                organisation_id=organisation_id) is None:
            raise NotFoundError("fleet", fleet_id)
        return fleet_repo.load_fleet(session=session, fleet_id=fleet_id)


def get_profile(db: Database, organisation_id: int, profile_id: int) -> ProfileRow:
    """The organisation's profile (NotFoundError when it has none with this id)."""
    with db.read() as session:
        return _profile_row(session, profile_id, organisation_id)


def list_profiles(db: Database, organisation_id: int, *, limit: int, offset: int
                  ) -> list[ProfileRow]:
    """The organisation's profiles, newest first."""
    with db.read() as session:
        return profile_repo.list_profiles(session=session, organisation_id=organisation_id,
                                          limit=limit, offset=offset)


def load_profile(db: Database, organisation_id: int, profile_id: int) -> Profile:
    """The points of the organisation's profile (timestamps with their UTC offsets)."""
    with db.read() as session:
        _profile_row(session, profile_id, organisation_id)
        return profile_repo.load_profile(session=session, profile_id=profile_id)


def get_forecast(db: Database, organisation_id: int, profile_id: int) -> ProfileForecastRow:
    """The forecast stored with the organisation's profile (NotFoundError naming the
    profile, or its forecast when it has none)."""
    with db.read() as session:
        _profile_row(session, profile_id, organisation_id)
        row = forecast_repo.get_forecast(session=session, profile_id=profile_id)
    if row is None:
        raise NotFoundError("forecast of profile", profile_id)
    return row


@dataclass(frozen=True)
class ForecastRecord:
    """What is known of a profile's stored forecast without reading its rows
    (``created_at``: when it was uploaded, UTC)."""

    profile_id: int
    rows: int
    file_name: str | None
    sha256: str
    issued_first: str
    issued_last: str
    created_at: datetime


def forecast_record(row: ProfileForecastRow) -> ForecastRecord:
    """The record of :func:`store_forecast`'s or :func:`get_forecast`'s answer."""
    created = row.created_at
    return ForecastRecord(profile_id=row.profile_id, rows=row.rows, file_name=row.file_name,
                          sha256=row.sha256, issued_first=row.issued_first,
                          issued_last=row.issued_last, created_at=created)


@dataclass(frozen=True)
class StoredForecast:
    """A profile's forecast as uploaded, and the profile's first step start (whose UTC
    offset the forecast's file is written in)."""

    forecast: UploadedForecast
    first_step: datetime


def load_forecast(db: Database, organisation_id: int, profile_id: int) -> StoredForecast:
    row = get_forecast(db, organisation_id, profile_id)
    profile = load_profile(db, organisation_id, profile_id)
    return StoredForecast(forecast_repo.decode_forecast(row), profile.timestamp[0])
