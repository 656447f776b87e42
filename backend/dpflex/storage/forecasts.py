"""Forecast repository: every query on ``profile_forecasts`` (one upload per profile)."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from dpflex.core.forecast import UploadedForecast
from dpflex.storage.codec import decode_array, encode_array
from dpflex.storage.models import ProfileForecastRow


def put_forecast(
    *, session: Session, profile_id: int, forecast: UploadedForecast, sha256: str,
    file_name: str | None, now: datetime,
) -> ProfileForecastRow:
    """Store ``forecast`` for the profile, replacing an earlier upload."""
    delete_forecast(session=session, profile_id=profile_id)
    data = np.vstack([forecast.issued_at_s, forecast.target_s, forecast.pv_kw,
                      forecast.temp_outdoor_c, forecast.ghi_w_m2])

    def iso(t: float) -> str:
        return datetime.fromtimestamp(t, tz=UTC).isoformat()

    row = ProfileForecastRow(
        profile_id=profile_id, rows=forecast.rows, file_name=file_name, sha256=sha256,
        issued_first=iso(float(forecast.issued_at_s.min())),
        issued_last=iso(float(forecast.issued_at_s.max())),
        data=encode_array(data, "f8"), created_at=now,
    )
    session.add(row)
    session.flush()
    return row


def get_forecast(*, session: Session, profile_id: int) -> ProfileForecastRow | None:
    return session.scalars(
        select(ProfileForecastRow).where(ProfileForecastRow.profile_id == profile_id)
    ).one_or_none()


def decode_forecast(row: ProfileForecastRow) -> UploadedForecast:
    """The stored rows as an :class:`UploadedForecast` (exactly as uploaded)."""
    data = decode_array(row.data, "f8", (5, row.rows))
    return UploadedForecast(*(np.array(data[i], dtype=np.float64) for i in range(5)))


def delete_forecast(*, session: Session, profile_id: int) -> bool:
    """Delete the profile's forecast; True if there was one."""
    done = session.execute(
        delete(ProfileForecastRow).where(ProfileForecastRow.profile_id == profile_id))
    return bool(getattr(done, "rowcount", 0))
