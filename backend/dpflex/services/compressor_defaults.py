"""An organisation's compressor defaults (docs/model.md, "Compressor protection"): the
minimum on and off time and the most starts per hour of every unit whose fleet row gives
none, used by a run whose control says none. Admins set them (``PATCH
/api/organisation/compressor-defaults``, ``dpflex orgs set-compressor-defaults``); each
change is audited as ``compressor_defaults_changed``.
"""

from __future__ import annotations

from dpflex.core.compressor import CompressorDefaults
from dpflex.core.errors import NotFoundError
from dpflex.storage import accounts as account_repo
from dpflex.storage.database import Database
from dpflex.storage.models import OrganisationRow

from .audit import Actor, record

__all__ = ["KEEP", "CompressorDefaults", "defaults_of", "get_defaults", "set_defaults"]

#: Keyword meaning "leave this one as it is" in :func:`set_defaults`.
KEEP = object()


def defaults_of(org: OrganisationRow) -> CompressorDefaults:
    return CompressorDefaults(org.compressor_min_on_minutes, org.compressor_min_off_minutes,
                              org.compressor_max_starts_per_hour)


def get_defaults(db: Database, organisation_id: int) -> CompressorDefaults:
    with db.read() as session:
        org = account_repo.get_organisation(session=session, organisation_id=organisation_id)
        if org is None:
            raise NotFoundError("organisation", organisation_id)
        return defaults_of(org)


def set_defaults(db: Database, organisation_id: int, *, actor: Actor,
                 min_on_minutes: object = KEEP, min_off_minutes: object = KEEP,
                 max_starts_per_hour: object = KEEP) -> CompressorDefaults:
    """Set the given defaults (None: unset it; :data:`KEEP`: leave it); range-checked by
    :class:`~dpflex.core.compressor.CompressorDefaults`."""
    with db.write() as session:
        org = account_repo.get_organisation(session=session, organisation_id=organisation_id)
        if org is None:
            raise NotFoundError("organisation", organisation_id)
        before = defaults_of(org)
        new = CompressorDefaults(
            before.min_on_minutes if min_on_minutes is KEEP else _opt(min_on_minutes),
            before.min_off_minutes if min_off_minutes is KEEP else _opt(min_off_minutes),
            (before.max_starts_per_hour if max_starts_per_hour is KEEP
             else _opt(max_starts_per_hour)))
        org.compressor_min_on_minutes = new.min_on_minutes
        org.compressor_min_off_minutes = new.min_off_minutes
        org.compressor_max_starts_per_hour = new.max_starts_per_hour
        record(session, actor, "compressor_defaults_changed", f"organisation {org.id}",
               {"before": before.record(), "after": new.record()})
        return new


def _opt(value: object) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return value  # type: ignore[return-value]  # refused by CompressorDefaults
    return float(value)
