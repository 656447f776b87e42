"""Run repository: every query on ``runs`` and ``run_results``.

State machine (the run row is the record of truth; the queue only delivers ids)::

    queued --claim--> running --store_result--> succeeded
      |                  |----finish(failed)--> failed
      |                  |----finish(cancelled)--> cancelled     (cancel_requested seen)
      |                  |----release--> queued                  (worker shutting down)
      |                  '----reap (lease expired / owner dead)--> queued, or failed
      '--request_cancel--> cancelled                              after max_attempts,
                                                                  or cancelled when its
                                                                  cancel was requested

Every transition is one conditional ``UPDATE ... WHERE status = ... [AND lease_owner =
...]``, so two workers can never both own a run, a worker that lost its lease cannot
write, and a delivered-twice queue message is a no-op.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from sqlalchemy import (
    ColumnElement,
    CursorResult,
    case,
    delete,
    func,
    null,
    or_,
    select,
    update,
)
from sqlalchemy.orm import Session, load_only

from dpflex.core.errors import ConflictError
from dpflex.core.run_lifecycle import check_move
from dpflex.storage.codec import decode_array, decode_strings, encode_array, encode_strings
from dpflex.storage.models import (
    ACTIVE_STATUSES,
    FleetRow,
    ProfileForecastRow,
    ProfileRow,
    RunResultRow,
    RunRow,
    RunStatus,
)
from dpflex.storage.records import FORECAST_BEFORE_FORECASTERS, METRICS, StoredMetrics

Q, R = RunStatus.QUEUED.value, RunStatus.RUNNING.value
S, F, C = RunStatus.SUCCEEDED.value, RunStatus.FAILED.value, RunStatus.CANCELLED.value


def _moving(source: str, *targets: str) -> ColumnElement[bool]:
    """The guard of a status update from ``source`` to (each of) ``targets``, checked
    against the run lifecycle's moves (dpflex.core.run_lifecycle)."""
    for target in targets:
        check_move(source, target)
    return RunRow.status == source



def _rowcount(result: Any) -> int:
    return int(cast(CursorResult[Any], result).rowcount)


def create_run(
    *,
    session: Session,
    fleet: FleetRow,
    profile: ProfileRow,
    privacy: dict[str, Any],
    control: dict[str, Any],
    accounting: dict[str, Any],
    steps: int,
    now: datetime,
) -> RunRow:
    """Insert a queued run of the fleet's organisation (the caller enqueues its id after
    the commit). The fleet and the profile belong to the same organisation."""
    if fleet.organisation_id != profile.organisation_id:
        raise ValueError(f"fleet {fleet.id} and profile {profile.id} belong to different "
                         "organisations")
    row = RunRow(
        organisation_id=fleet.organisation_id, fleet_id=fleet.id, profile_id=profile.id,
        fleet_name=fleet.name,
        profile_name=profile.name, status=Q, privacy=privacy, control=control,
        accounting=accounting, steps=steps, n_buildings=fleet.n_buildings, progress_step=0,
        attempts=0, cancel_requested=False, created_at=now, enqueued_at=now,
    )
    session.add(row)
    session.flush()
    return row


def get_run(*, session: Session, run_id: int, organisation_id: int | None = None
            ) -> RunRow | None:
    """The run, or None; with ``organisation_id`` only if it belongs to it."""
    if organisation_id is None:
        return session.get(RunRow, run_id)
    return session.scalars(select(RunRow).where(
        RunRow.id == run_id, RunRow.organisation_id == organisation_id)).one_or_none()


RUN_SORTS = ("created", "duration", "rmse")
"""What a run list can be sorted by: creation (id), duration (finished - started) [s],
tracking RMSE over all steps (``metrics.rmse_all_kw``) [kW]."""


@dataclass(frozen=True)
class RunFilter:
    """Which runs a list shows (None: any). ``controller`` and ``forecaster`` match the
    run's control settings ``controller`` and ``forecast``."""

    organisation_id: int | None = None
    status: str | None = None
    fleet_id: int | None = None
    profile_id: int | None = None
    controller: str | None = None
    forecaster: str | None = None


def _where(stmt: Any, f: RunFilter) -> Any:
    if f.organisation_id is not None:
        stmt = stmt.where(RunRow.organisation_id == f.organisation_id)
    if f.status is not None:
        stmt = stmt.where(RunRow.status == f.status)
    if f.fleet_id is not None:
        stmt = stmt.where(RunRow.fleet_id == f.fleet_id)
    if f.profile_id is not None:
        stmt = stmt.where(RunRow.profile_id == f.profile_id)
    if f.controller is not None:
        stmt = stmt.where(RunRow.control["controller"].as_string() == f.controller)
    if f.forecaster is not None:
        # runs stored before forecasters had none: they planned on perfect forecasts
        forecast = func.coalesce(RunRow.control["forecast"].as_string(),
                                 FORECAST_BEFORE_FORECASTERS)
        stmt = stmt.where(forecast == f.forecaster)
    return stmt


def duration_s_expression(dialect: str) -> Any:
    """SQL for finished_at - started_at [s] (NULL while either is unset)."""
    if dialect == "postgresql":
        return func.extract("epoch", RunRow.finished_at - RunRow.started_at)
    return (func.julianday(RunRow.finished_at) - func.julianday(RunRow.started_at)) * 86400.0


def list_runs(
    *, session: Session, limit: int, offset: int, status: str | None = None,
    organisation_id: int | None = None, where: RunFilter | None = None,
    sort: str = "created", descending: bool = True,
) -> list[RunRow]:
    """Runs matching ``where`` (or ``status`` and ``organisation_id``), sorted by ``sort``
    (one of :data:`RUN_SORTS`; runs without a duration or an RMSE come last either way,
    ties newest first), ``limit`` from ``offset``."""
    if sort not in RUN_SORTS:
        raise ValueError(f"sort must be one of {RUN_SORTS}, got {sort!r}")
    f = where or RunFilter(organisation_id=organisation_id, status=status)
    stmt = _where(select(RunRow), f)
    if sort != "created":
        dialect = session.get_bind().dialect.name
        key = (duration_s_expression(dialect) if sort == "duration"
               else RunRow.metrics["rmse_all_kw"].as_float())
        stmt = stmt.order_by(key.is_(None), key.desc() if descending else key.asc(),
                             RunRow.id.desc())
    else:
        stmt = stmt.order_by(RunRow.id.desc() if descending else RunRow.id.asc())
    return list(session.scalars(stmt.limit(limit).offset(offset)))


def count_runs(*, session: Session, status: str | None = None,
               organisation_id: int | None = None, where: RunFilter | None = None) -> int:
    f = where or RunFilter(organisation_id=organisation_id, status=status)
    return int(session.scalar(_where(select(func.count()).select_from(RunRow), f)) or 0)


def count_active_runs(*, session: Session, organisation_id: int) -> int:
    """Queued and running runs of the organisation (the active-runs quota)."""
    return int(session.scalar(
        select(func.count()).select_from(RunRow)
        .where(RunRow.organisation_id == organisation_id,
               RunRow.status.in_(ACTIVE_STATUSES))) or 0)


def stored_bytes(*, session: Session, organisation_id: int) -> int:
    """What the organisation stores: uploaded fleets, profiles and their forecasts, and run
    results [bytes] (the stored-bytes quota)."""
    total = 0
    for model in (FleetRow, ProfileRow, RunRow):
        total += int(session.scalar(
            select(func.coalesce(func.sum(model.stored_bytes), 0))
            .where(model.organisation_id == organisation_id)) or 0)
    total += int(session.scalar(
        select(func.coalesce(func.sum(func.length(ProfileForecastRow.data)), 0))
        .join(ProfileRow, ProfileRow.id == ProfileForecastRow.profile_id)
        .where(ProfileRow.organisation_id == organisation_id)) or 0)
    return total


def active_run_ids(
    *, session: Session, fleet_id: int | None = None, profile_id: int | None = None
) -> list[int]:
    """Ids of queued or running runs that use the fleet or the profile."""
    stmt = select(RunRow.id).where(RunRow.status.in_(ACTIVE_STATUSES)).order_by(RunRow.id)
    if fleet_id is not None:
        stmt = stmt.where(RunRow.fleet_id == fleet_id)
    if profile_id is not None:
        stmt = stmt.where(RunRow.profile_id == profile_id)
    return list(session.scalars(stmt))


def mark_enqueued(*, session: Session, run_ids: Sequence[int], now: datetime) -> None:
    if run_ids:
        session.execute(
            update(RunRow).where(RunRow.id.in_(run_ids), RunRow.status == Q)
            .values(enqueued_at=now).execution_options(synchronize_session=False)
        )


def claim_run(
    *, session: Session, run_id: int, owner: str, now: datetime, lease_s: float
) -> bool:
    """Take a queued run: running, leased to ``owner``, one more attempt. False when the
    run is not queued (already claimed, finished, cancelled or unknown)."""
    result = session.execute(
        update(RunRow)
        .where(RunRow.id == run_id, _moving(Q, R), RunRow.cancel_requested.is_(False))
        .values(
            status=R, lease_owner=owner, lease_expires_at=now + timedelta(seconds=lease_s),
            heartbeat_at=now, attempts=RunRow.attempts + 1,
            started_at=func.coalesce(RunRow.started_at, now), progress_step=0, error=None,
            metrics=null(),
        )
        .execution_options(synchronize_session=False)
    )
    return _rowcount(result) == 1


def heartbeat(
    *, session: Session, run_id: int, owner: str, step: int, now: datetime, lease_s: float,
    live: dict[str, Any] | None = None,
) -> bool:
    """Renew the lease and record progress (and ``live``, the tracking of the steps
    finished so far: :class:`dpflex.storage.records.StoredMetrics`); False when ``owner``
    no longer holds it."""
    values: dict[str, Any] = {"progress_step": step, "heartbeat_at": now,
                              "lease_expires_at": now + timedelta(seconds=lease_s)}
    if live is not None:
        values["metrics"] = METRICS.encode(StoredMetrics(live=live))
    result = session.execute(
        update(RunRow)
        .where(RunRow.id == run_id, RunRow.status == R, RunRow.lease_owner == owner)
        .values(**values)
        .execution_options(synchronize_session=False)
    )
    return _rowcount(result) == 1


def cancel_requested(*, session: Session, run_id: int) -> bool:
    flag = session.scalar(select(RunRow.cancel_requested).where(RunRow.id == run_id))
    return bool(flag)


def request_cancel(*, session: Session, run_id: int, now: datetime) -> str:
    """Cancel a run: a queued one at once, a running one cooperatively (its worker stops
    before its next step). Returns the status after the request.

    Raises
    ------
    ConflictError : the run already succeeded or failed
    """
    result = session.execute(
        update(RunRow).where(RunRow.id == run_id, _moving(Q, C))
        .values(status=C, cancel_requested=True, finished_at=now,
                lease_owner=None, lease_expires_at=None)
        .execution_options(synchronize_session=False)
    )
    if _rowcount(result) == 1:
        return RunStatus.CANCELLED.value
    result = session.execute(
        update(RunRow).where(RunRow.id == run_id, RunRow.status == R)
        .values(cancel_requested=True).execution_options(synchronize_session=False)
    )
    if _rowcount(result) == 1:
        return R
    status = session.scalar(select(RunRow.status).where(RunRow.id == run_id))
    if status == RunStatus.CANCELLED.value:
        return status
    raise ConflictError(f"run {run_id} has already {status}; only queued or running runs "
                        "can be cancelled")


def finish_run(
    *,
    session: Session,
    run_id: int,
    owner: str,
    status: str,
    now: datetime,
    error: dict[str, Any] | None = None,
    progress_step: int | None = None,
    live: dict[str, Any] | None = None,
) -> bool:
    """End a running run owned by ``owner`` as failed or cancelled; ``live``: the tracking
    of every step it finished (as :func:`heartbeat` writes it), so that what the run page
    keeps agrees with ``progress_step`` and not with the last heartbeat before the end."""
    values: dict[str, Any] = {"status": status, "finished_at": now, "error": error,
                              "lease_owner": None, "lease_expires_at": None}
    if progress_step is not None:
        values["progress_step"] = progress_step
    if live is not None:
        values["metrics"] = METRICS.encode(StoredMetrics(live=live))
    result = session.execute(
        update(RunRow).where(RunRow.id == run_id, _moving(R, status), RunRow.lease_owner == owner)
        .values(**values).execution_options(synchronize_session=False)
    )
    return _rowcount(result) == 1


def release_run(*, session: Session, run_id: int, owner: str, now: datetime) -> bool:
    """Give a running run back to the queue (its worker is stopping); the attempt it
    used is not counted. A run whose cancel was requested ends ``cancelled`` instead."""
    cancelled = RunRow.cancel_requested.is_(True)
    result = session.execute(
        update(RunRow).where(RunRow.id == run_id, _moving(R, Q, C), RunRow.lease_owner == owner)
        .values(status=case((cancelled, C), else_=Q),
                finished_at=case((cancelled, now), else_=None),
                lease_owner=None, lease_expires_at=None, progress_step=0, metrics=null(),
                attempts=RunRow.attempts - 1, enqueued_at=now)
        .execution_options(synchronize_session=False)
    )
    return _rowcount(result) == 1


@dataclass(frozen=True)
class ResultData:
    """What :func:`store_result` writes (see :class:`RunResultRow`): build it with
    :meth:`from_arrays`, which encodes the per-building arrays as
    :func:`get_building_record` decodes them."""

    steps: int
    n_buildings: int
    timeseries: dict[str, Any]
    solver: dict[str, Any]
    building_ids: bytes
    hvac_on: bytes
    temp_indoor_c: bytes
    manifest_json: str
    metrics: dict[str, Any]

    @classmethod
    def from_arrays(  # noqa: PLR0913  keyword-only, one per stored part of a result
        cls, *, steps: int, n_buildings: int, timeseries: dict[str, Any],
        solver: dict[str, Any], building_ids: Sequence[str], hvac_on: npt.ArrayLike,
        temp_indoor_c: npt.ArrayLike, manifest_json: str, metrics: dict[str, Any],
    ) -> ResultData:
        """The stored form of a result: the N ``building_ids``, ``hvac_on`` (K, N) [0/1]
        and ``temp_indoor_c`` (K, N) [°C] compressed (encoded before any transaction
        opens, so the write lock is held only for the write)."""
        return cls(steps=steps, n_buildings=n_buildings, timeseries=timeseries, solver=solver,
                   building_ids=encode_strings(building_ids),
                   hvac_on=encode_array(hvac_on, "i1"),
                   temp_indoor_c=encode_array(temp_indoor_c, "f8"),
                   manifest_json=manifest_json, metrics=metrics)

    @property
    def stored_bytes(self) -> int:
        """Size of the stored result: its binary arrays and manifest [bytes]."""
        return (len(self.building_ids) + len(self.hvac_on) + len(self.temp_indoor_c)
                + len(self.manifest_json.encode()))


def store_result(
    *, session: Session, run_id: int, owner: str, data: ResultData, now: datetime
) -> bool:
    """Mark the run succeeded and write its result, in the caller's transaction, only if
    ``owner`` still holds the lease. A previous result row of the run (a retried write)
    is replaced, so there is never more than one."""
    result = session.execute(
        update(RunRow).where(RunRow.id == run_id, _moving(R, S), RunRow.lease_owner == owner)
        .values(status=S, finished_at=now,
                metrics=METRICS.encode(StoredMetrics(summary=data.metrics)),
                progress_step=data.steps, stored_bytes=data.stored_bytes, lease_owner=None,
                lease_expires_at=None, error=None)
        .execution_options(synchronize_session=False)
    )
    if _rowcount(result) != 1:
        return False
    session.execute(delete(RunResultRow).where(RunResultRow.run_id == run_id))
    session.add(RunResultRow(
        run_id=run_id, steps=data.steps, n_buildings=data.n_buildings,
        timeseries=data.timeseries, solver=data.solver, building_ids=data.building_ids,
        hvac_on=data.hvac_on, temp_indoor_c=data.temp_indoor_c,
        manifest_json=data.manifest_json, created_at=now,
    ))
    return True


def live_tracking(row: RunRow) -> dict[str, Any] | None:
    """The tracking so far a running (or failed, cancelled) run recorded, or None."""
    live = METRICS.decode(row.metrics).live
    return None if live is None else dict(live)


@dataclass(frozen=True, eq=False)
class BuildingRecord:
    """What a succeeded run stored per building: ``hvac_on`` (K, N) [0/1] and
    ``temp_indoor_c`` (K, N) at the start of each step [°C], the N ``building_ids``
    and the K step ``timestamps`` (ISO 8601)."""

    timestamps: list[str]
    building_ids: list[str]
    hvac_on: npt.NDArray[np.int8]
    temp_indoor_c: npt.NDArray[np.float64]


def get_building_record(*, session: Session, run_id: int) -> BuildingRecord | None:
    """The run's per-building record, decoded; None without a stored result."""
    result = get_result(session=session, run_id=run_id, columns=[
        "steps", "n_buildings", "timeseries", "building_ids", "hvac_on", "temp_indoor_c"])
    if result is None:
        return None
    shape = (int(result.steps), int(result.n_buildings))
    return BuildingRecord(
        timestamps=[str(t) for t in result.timeseries["timestamp"]],
        building_ids=decode_strings(result.building_ids),
        hvac_on=np.asarray(decode_array(result.hvac_on, "i1", shape), dtype=np.int8),
        temp_indoor_c=np.asarray(decode_array(result.temp_indoor_c, "f8", shape),
                                 dtype=np.float64))


def get_result(
    *, session: Session, run_id: int, columns: Sequence[str] | None = None
) -> RunResultRow | None:
    """The result row; ``columns`` loads only those attributes (the blobs are large)."""
    stmt = select(RunResultRow).where(RunResultRow.run_id == run_id)
    if columns is not None:
        stmt = stmt.options(load_only(*(getattr(RunResultRow, c) for c in columns)))
    return session.scalars(stmt).one_or_none()


def count_results(*, session: Session, run_id: int) -> int:
    return int(session.scalar(
        select(func.count()).select_from(RunResultRow).where(RunResultRow.run_id == run_id)
    ) or 0)


def delete_run(*, session: Session, run_id: int) -> None:
    session.execute(delete(RunResultRow).where(RunResultRow.run_id == run_id))
    session.execute(delete(RunRow).where(RunRow.id == run_id))


@dataclass(frozen=True)
class ReapReport:
    requeued: list[int]
    failed: list[int]
    cancelled: list[int]


def reap_stale_runs(
    *,
    session: Session,
    now: datetime,
    max_attempts: int,
    owner_is_dead: Callable[[str], bool] = lambda _owner: False,
) -> ReapReport:
    """Runs whose worker stopped: lease expired, or ``owner_is_dead(owner)`` (a worker on
    this host whose process is gone). A run whose cancel was requested ends
    ``cancelled``; the others go back to the queue, or fail once they have used
    ``max_attempts`` attempts. A queued run with its cancel flag set (which no worker
    will claim) ends ``cancelled`` too."""
    result = session.execute(
        update(RunRow).where(_moving(Q, C), RunRow.cancel_requested.is_(True))
        .values(status=C, finished_at=now, lease_owner=None,
                lease_expires_at=None)
        .returning(RunRow.id).execution_options(synchronize_session=False)
    )
    cancelled: list[int] = [int(r) for r in result.scalars()]
    candidates = session.execute(
        select(RunRow.id, RunRow.lease_owner, RunRow.lease_expires_at, RunRow.attempts,
               RunRow.cancel_requested)
        .where(RunRow.status == R)
    ).all()
    requeued: list[int] = []
    failed: list[int] = []
    values: dict[str, Any]
    for run_id, owner, expires, attempts, cancel in candidates:
        expired = expires is None or expires < now
        if not (expired or (owner is not None and owner_is_dead(owner))):
            continue
        guard = [RunRow.id == run_id, _moving(R, C, F, Q)]
        guard.append(RunRow.lease_owner == owner if owner is not None
                     else RunRow.lease_owner.is_(None))
        if cancel:
            values = {"status": RunStatus.CANCELLED.value, "finished_at": now,
                      "lease_owner": None, "lease_expires_at": None}
            target = cancelled
        elif attempts >= max_attempts:
            values = {
                "status": RunStatus.FAILED.value, "finished_at": now, "lease_owner": None,
                "lease_expires_at": None,
                "error": {"error": "WorkerLostError",
                          "detail": f"the worker running this run stopped {attempts} times "
                                    f"(max_attempts = {max_attempts}); last owner {owner}"},
            }
            target = failed
        else:
            values = {"status": Q, "lease_owner": None, "lease_expires_at": None,
                      "progress_step": 0, "enqueued_at": now, "metrics": null()}
            target = requeued
        result = session.execute(update(RunRow).where(*guard).values(**values)
                                 .execution_options(synchronize_session=False))
        if _rowcount(result) == 1:
            target.append(int(run_id))
    return ReapReport(requeued, failed, cancelled)


def queued_run_ids(*, session: Session, enqueued_before: datetime | None = None) -> list[int]:
    """Queued runs (not cancelled), oldest first; ``enqueued_before`` keeps those whose
    last enqueue is older."""
    stmt = select(RunRow.id).where(RunRow.status == Q).order_by(RunRow.id)
    if enqueued_before is not None:
        stmt = stmt.where(or_(RunRow.enqueued_at.is_(None),
                              RunRow.enqueued_at < enqueued_before))
    return list(session.scalars(stmt))
