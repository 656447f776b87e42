"""Per-organisation quotas, checked in the write transaction of what would exceed them:
queued + running runs (429), stored bytes of fleets, profiles and run results (413) and
buildings per fleet (413). The error names the quota's setting."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from dpflex.config import Settings
from dpflex.storage import runs as run_repo
from dpflex.storage.models import OrganisationRow

from .errors import QuotaExceededError

MB = 1024 * 1024


def _lock_organisation(session: Session, organisation_id: int) -> None:
    """Serialise the quota checks of one organisation (PostgreSQL row lock; SQLite's
    write transactions are serial already)."""
    if session.get_bind().dialect.name != "sqlite":
        session.execute(
            select(OrganisationRow.id)
            .where(OrganisationRow.id == organisation_id)
            .with_for_update()
        )


def check_upload(
    session: Session,
    settings: Settings,
    organisation_id: int,
    *,
    new_bytes: int,
    buildings: int | None = None,
) -> None:
    if buildings is not None and buildings > settings.quota_buildings_per_fleet:
        raise QuotaExceededError(
            "quota_buildings_per_fleet",
            f"a fleet of {buildings} buildings is above the quota of "
            f"{settings.quota_buildings_per_fleet} buildings per fleet "
            "(DPFLEX_QUOTA_BUILDINGS_PER_FLEET)"
        )
    _lock_organisation(session, organisation_id)
    used = run_repo.stored_bytes(session=session, organisation_id=organisation_id)
    limit = int(settings.quota_stored_mb * MB)
    if used + new_bytes > limit:
        raise QuotaExceededError(
            "quota_stored_mb",
            f"storing {new_bytes / MB:.2f} MB more would bring the organisation to "
            f"{(used + new_bytes) / MB:.2f} MB, above its quota of "
            f"{settings.quota_stored_mb:g} MB (DPFLEX_QUOTA_STORED_MB); delete fleets, "
            "profiles or runs first"
        )


def check_new_run(session: Session, settings: Settings, organisation_id: int) -> None:
    _lock_organisation(session, organisation_id)
    active = run_repo.count_active_runs(session=session, organisation_id=organisation_id)
    if active >= settings.quota_active_runs:
        raise QuotaExceededError(
            "quota_active_runs",
            f"the organisation has {active} queued or running runs, its quota "
            f"(DPFLEX_QUOTA_ACTIVE_RUNS = {settings.quota_active_runs}); wait for one to "
            "finish or cancel one"
        )
    used = run_repo.stored_bytes(session=session, organisation_id=organisation_id)
    if used >= settings.quota_stored_mb * MB:
        raise QuotaExceededError(
            "quota_stored_mb",
            f"the organisation stores {used / MB:.2f} MB, its quota of "
            f"{settings.quota_stored_mb:g} MB (DPFLEX_QUOTA_STORED_MB): a run's results "
            "would not fit; delete fleets, profiles or runs first"
        )
