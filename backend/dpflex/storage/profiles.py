"""Profile repository: every query on ``profiles`` and ``profile_points``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from dpflex.core.profile import Profile
from dpflex.storage.models import ProfileForecastRow, ProfilePointRow, ProfileRow
from dpflex.storage.pv_sources import default_source


def create_profile(  # noqa: PLR0913  keyword-only, one per column of profiles
    *,
    session: Session,
    organisation_id: int,
    name: str,
    profile: Profile,
    sha256: str,
    now: datetime,
    file_name: str | None = None,
    key: str | None = None,
    provenance: dict[str, Any] | None = None,
    stored_bytes: int = 0,
    pv_source_id: int | None = None,
) -> ProfileRow:
    """Insert a profile of the organisation and its points (one bulk insert); returns
    the profile row. ``stored_bytes``: the size of the file it came from [bytes];
    ``pv_source_id``: its PV source (of the organisation: the caller checks), None for the
    organisation's default source."""
    if pv_source_id is None:
        pv_source_id = default_source(session=session, organisation_id=organisation_id,
                                      now=now).id
    row = ProfileRow(
        organisation_id=organisation_id, pv_source_id=pv_source_id, stored_bytes=stored_bytes,
        name=name, key=key,
        steps=profile.steps, t_step_h=profile.t_step_h,
        start=profile.timestamp[0].isoformat(), end=profile.timestamp[-1].isoformat(),
        has_base_load=profile.base_load_kw is not None,
        negative_pv_clipped=profile.negative_pv_clipped,
        pv_peak_kw=float(profile.pv_kw.max()), file_name=file_name, sha256=sha256,
        provenance=provenance, created_at=now,
    )
    session.add(row)
    session.flush()
    pv = profile.pv_kw.tolist()
    temp = profile.temp_outdoor_c.tolist()
    ghi = profile.ghi_w_m2.tolist()
    base = None if profile.base_load_kw is None else profile.base_load_kw.tolist()
    records = [
        {"profile_id": row.id, "step": k, "timestamp": ts.isoformat(), "pv_kw": pv[k],
         "temp_outdoor_c": temp[k], "ghi_w_m2": ghi[k],
         "base_load_kw": None if base is None else base[k]}
        for k, ts in enumerate(profile.timestamp)
    ]
    session.execute(insert(ProfilePointRow), records)
    return row


def get_profile(
    *, session: Session, profile_id: int, for_update: bool = False,
    organisation_id: int | None = None,
) -> ProfileRow | None:
    """The profile, or None; with ``organisation_id`` only if it belongs to it."""
    stmt = select(ProfileRow).where(ProfileRow.id == profile_id)
    if organisation_id is not None:
        stmt = stmt.where(ProfileRow.organisation_id == organisation_id)
    if for_update:
        stmt = stmt.with_for_update()
    return session.scalars(stmt).one_or_none()


def get_profile_by_key(*, session: Session, organisation_id: int, key: str
                       ) -> ProfileRow | None:
    return session.scalars(select(ProfileRow).where(
        ProfileRow.organisation_id == organisation_id, ProfileRow.key == key)).one_or_none()


def profiles_like(*, session: Session, organisation_id: int, profile: Profile
                  ) -> list[ProfileRow]:
    """The organisation's profiles, oldest first, with the steps, step length, first and
    last timestamp and PV peak of ``profile``: the only ones that can hold the same
    points."""
    return list(session.scalars(select(ProfileRow).where(
        ProfileRow.organisation_id == organisation_id, ProfileRow.steps == profile.steps,
        ProfileRow.t_step_h == profile.t_step_h,
        ProfileRow.start == profile.timestamp[0].isoformat(),
        ProfileRow.end == profile.timestamp[-1].isoformat(),
        ProfileRow.pv_peak_kw == float(profile.pv_kw.max())).order_by(ProfileRow.id)))


def list_profiles(*, session: Session, organisation_id: int, limit: int, offset: int
                  ) -> list[ProfileRow]:
    stmt = (select(ProfileRow).where(ProfileRow.organisation_id == organisation_id)
            .order_by(ProfileRow.id.desc()).limit(limit).offset(offset))
    return list(session.scalars(stmt))


def starts(*, session: Session, profile_ids: list[int]) -> dict[int, str]:
    """The first timestamp (as stored, with its UTC offset) of each of these profiles that
    still exists, by profile id."""
    if not profile_ids:
        return {}
    rows = session.execute(select(ProfileRow.id, ProfileRow.start)
                           .where(ProfileRow.id.in_(sorted(set(profile_ids))))).all()
    return {int(pid): str(start) for pid, start in rows}


def load_profile(*, session: Session, profile_id: int) -> Profile:
    """The stored profile as a :class:`Profile` (timestamps with their original offsets)."""
    head = _head(session, profile_id)
    stamps, pv, temp, ghi, base = _point_columns(session, head)
    return Profile(
        timestamp=tuple(datetime.fromisoformat(t) for t in stamps),
        pv_kw=pv,
        temp_outdoor_c=temp,
        ghi_w_m2=ghi,
        t_step_h=head.t_step_h,
        base_load_kw=base,
        negative_pv_clipped=head.negative_pv_clipped,
    )


def load_profile_series(*, session: Session, profile_id: int) -> tuple[
        list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """A stored profile's timestamps as stored (ISO 8601 strings, offsets kept) and its
    ``pv_kw``, ``temp_outdoor_c``, ``ghi_w_m2`` and ``base_load_kw`` (None when the profile
    has none) as float arrays, without parsing a timestamp: what a figure needs."""
    return _point_columns(session, _head(session, profile_id))


def _head(session: Session, profile_id: int) -> ProfileRow:
    head = get_profile(session=session, profile_id=profile_id)
    if head is None:
        raise LookupError(f"profile {profile_id} does not exist")
    return head


def _point_columns(session: Session, head: ProfileRow) -> tuple[
        list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The profile's points in step order, one column each (see load_profile_series)."""
    rows = session.execute(
        select(ProfilePointRow.timestamp, ProfilePointRow.pv_kw, ProfilePointRow.temp_outdoor_c,
               ProfilePointRow.ghi_w_m2, ProfilePointRow.base_load_kw)
        .where(ProfilePointRow.profile_id == head.id)
        .order_by(ProfilePointRow.step)
    ).all()
    columns = list(zip(*rows, strict=True)) if rows else [()] * 5

    def floats(k: int) -> np.ndarray:
        return np.array(columns[k], dtype=np.float64)

    base = floats(4) if head.has_base_load else None
    return list(columns[0]), floats(1), floats(2), floats(3), base


def delete_profile(*, session: Session, profile_id: int) -> None:
    session.execute(delete(ProfileForecastRow).where(ProfileForecastRow.profile_id == profile_id))
    session.execute(delete(ProfilePointRow).where(ProfilePointRow.profile_id == profile_id))
    session.execute(delete(ProfileRow).where(ProfileRow.id == profile_id))
