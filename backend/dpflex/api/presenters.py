"""Rows -> response bodies."""

from __future__ import annotations

from dpflex.core.profile import utc_offset_minutes
from dpflex.core.run_lifecycle import RunStatus
from dpflex.services.datasets import Duplicate, FleetRecord, ProfileRecord
from dpflex.services.runs import RunRecord, summary_metrics

from .schemas import DuplicateOut, FleetOut, ProfileOut, ProgressOut, RunOut


def duplicate_out(kind: str, same: Duplicate | None, stored_id: int) -> DuplicateOut | None:
    """What an upload answers when its content was stored already (``kind``: fleet or
    profile; ``stored_id``: the id the upload got)."""
    if same is None:
        return None
    return DuplicateOut(
        id=same.id, name=same.name,
        message=f"{kind} {same.id} ('{same.name}') has the same content; this upload is "
        f"stored again as {kind} {stored_id} (delete it if it was not meant)")


def fleet_out(row: FleetRecord, *, with_fit_report: bool = False) -> FleetOut:
    report = (row.provenance or {}).get("fit_report") if with_fit_report else None
    return FleetOut(
        fit_report=report,
        id=row.id, name=row.name, buildings=row.n_buildings,
        hvac_power_total_kw=row.hvac_power_total_kw, file_name=row.file_name,
        sha256=row.sha256, key=row.key, created_at=row.created_at,
        links={"self": f"/api/fleets/{row.id}",
               "buildings_csv": f"/api/fleets/{row.id}/buildings.csv"},
    )


def profile_out(row: ProfileRecord) -> ProfileOut:
    return ProfileOut(
        id=row.id, name=row.name, pv_source_id=row.pv_source_id, steps=row.steps,
        step_minutes=row.t_step_h * 60.0,
        t_step_h=row.t_step_h, start=row.start, end=row.end, has_base_load=row.has_base_load,
        negative_pv_clipped=row.negative_pv_clipped, pv_peak_kw=row.pv_peak_kw,
        file_name=row.file_name, sha256=row.sha256, key=row.key, created_at=row.created_at,
        utc_offset_minutes=utc_offset_minutes(row.start),
        links={"self": f"/api/profiles/{row.id}", "csv": f"/api/profiles/{row.id}.csv"},
    )


def run_out(row: RunRecord, site_utc_offset_minutes: int | None = None) -> RunOut:
    """``site_utc_offset_minutes``: see :func:`dpflex.services.runs.site_offsets`."""
    links = {"self": f"/api/runs/{row.id}", "cancel": f"/api/runs/{row.id}/cancel",
             "page": f"/runs/{row.id}"}
    if row.status == RunStatus.SUCCEEDED.value:
        links.update({
            "timeseries_csv": f"/api/runs/{row.id}/timeseries.csv",
            "buildings_csv": f"/api/runs/{row.id}/buildings.csv",
            "manifest_json": f"/api/runs/{row.id}/manifest.json",
            "forecasts_csv": f"/api/runs/{row.id}/forecasts.csv",
        })
    steps = max(row.steps, 1)
    started, finished = row.started_at, row.finished_at
    duration_s = (None if started is None or finished is None
                  else (finished - started).total_seconds())
    metrics = summary_metrics(row)
    return RunOut(
        id=row.id, status=row.status,
        fleet_id=row.fleet_id, profile_id=row.profile_id, fleet_name=row.fleet_name,
        profile_name=row.profile_name, n_buildings=row.n_buildings, privacy=row.privacy,
        control=row.control,
        progress=ProgressOut(step=row.progress_step, steps=row.steps,
                             fraction=row.progress_step / steps),
        accounting=row.accounting, metrics=metrics, error=row.error,
        attempts=row.attempts, worker=row.lease_owner, cancel_requested=row.cancel_requested,
        created_at=row.created_at,
        started_at=started, finished_at=finished, duration_s=duration_s,
        heartbeat_at=row.heartbeat_at, site_utc_offset_minutes=site_utc_offset_minutes,
        links=links,
    )
