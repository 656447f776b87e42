"""SQLAlchemy 2 models: fleets with buildings, profiles with points, runs and results.

Size: a fleet is one row per building and a profile one row per step (both small). A
run's per-building result (hvac_on and temp_indoor_c, K steps x N buildings: 4.3 M
building-steps for 10,000 buildings over 432 steps) is NOT stored as rows: it is two
zlib-compressed binary arrays in one ``run_results`` row (int8 and float64, row-major
(K, N)), together with the per-step time series as JSON columns, so a large run adds a
few tens of MB and one row, and exports are regenerated from it by ``dpflex.io``.
"""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class RunStatus(enum.StrEnum):
    """Where a run is in its life. ``queued`` and ``running`` are active."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


ACTIVE_STATUSES = (RunStatus.QUEUED.value, RunStatus.RUNNING.value)
FINAL_STATUSES = (RunStatus.SUCCEEDED.value, RunStatus.FAILED.value, RunStatus.CANCELLED.value)

_TZ = DateTime(timezone=True)


class FleetRow(Base):
    """An uploaded fleet. ``key`` is set for fixed fleets such as the demo's ("demo")."""

    __tablename__ = "fleets"
    __table_args__ = {"sqlite_autoincrement": True}  # never reuse a deleted id

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200))
    key: Mapped[str | None] = mapped_column(String(64), unique=True)
    n_buildings: Mapped[int] = mapped_column(Integer)
    hvac_power_total_kw: Mapped[float] = mapped_column(Double)
    file_name: Mapped[str | None] = mapped_column(String(300))
    sha256: Mapped[str] = mapped_column(String(64))
    provenance: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(_TZ)

    buildings: Mapped[list[BuildingRow]] = relationship(
        back_populates="fleet", cascade="all, delete-orphan", passive_deletes=True,
        order_by="BuildingRow.position",
    )


class BuildingRow(Base):
    """One building of a fleet (DOMAIN section 2 columns), in file order (``position``)."""

    __tablename__ = "buildings"
    __table_args__ = (UniqueConstraint("fleet_id", "building_id"),)

    fleet_id: Mapped[int] = mapped_column(
        ForeignKey("fleets.id", ondelete="CASCADE"), primary_key=True
    )
    position: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    building_id: Mapped[str] = mapped_column(String(200))
    thermal_resistance_c_per_kw: Mapped[float] = mapped_column(Double)
    thermal_capacitance_kwh_per_c: Mapped[float] = mapped_column(Double)
    hvac_power_kw: Mapped[float] = mapped_column(Double)
    cop: Mapped[float] = mapped_column(Double)
    solar_aperture_m2: Mapped[float] = mapped_column(Double)
    internal_gain_kw: Mapped[float] = mapped_column(Double)
    temp_min_c: Mapped[float] = mapped_column(Double)
    temp_max_c: Mapped[float] = mapped_column(Double)
    temp_setpoint_c: Mapped[float] = mapped_column(Double)
    temp_initial_c: Mapped[float] = mapped_column(Double)

    fleet: Mapped[FleetRow] = relationship(back_populates="buildings")


class ProfileRow(Base):
    """An uploaded PV and weather profile."""

    __tablename__ = "profiles"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200))
    key: Mapped[str | None] = mapped_column(String(64), unique=True)
    steps: Mapped[int] = mapped_column(Integer)
    t_step_h: Mapped[float] = mapped_column(Double)
    start: Mapped[str] = mapped_column(String(40))
    end: Mapped[str] = mapped_column(String(40))
    has_base_load: Mapped[bool] = mapped_column(Boolean)
    negative_pv_clipped: Mapped[int] = mapped_column(Integer)
    pv_peak_kw: Mapped[float] = mapped_column(Double)
    file_name: Mapped[str | None] = mapped_column(String(300))
    sha256: Mapped[str] = mapped_column(String(64))
    provenance: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(_TZ)

    points: Mapped[list[ProfilePointRow]] = relationship(
        back_populates="profile", cascade="all, delete-orphan", passive_deletes=True,
        order_by="ProfilePointRow.step",
    )


class ProfileForecastRow(Base):
    """The forecast uploaded for a profile (one per profile; a new upload replaces it).

    ``data`` is a zlib-compressed float64 (5, R) row-major array: issued_at and the
    target step start (seconds since the epoch), pv_kw, temp_outdoor_c, ghi_w_m2 (nan:
    not forecast), in file order (``dpflex.storage.forecasts``).
    """

    __tablename__ = "profile_forecasts"

    profile_id: Mapped[int] = mapped_column(
        ForeignKey("profiles.id", ondelete="CASCADE"), primary_key=True
    )
    rows: Mapped[int] = mapped_column(Integer)
    file_name: Mapped[str | None] = mapped_column(String(300))
    sha256: Mapped[str] = mapped_column(String(64))
    issued_first: Mapped[str] = mapped_column(String(40))
    issued_last: Mapped[str] = mapped_column(String(40))
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(_TZ)


class ProfilePointRow(Base):
    """One step of a profile. The timestamp is kept as given (ISO 8601 with its offset)."""

    __tablename__ = "profile_points"

    profile_id: Mapped[int] = mapped_column(
        ForeignKey("profiles.id", ondelete="CASCADE"), primary_key=True
    )
    step: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    timestamp: Mapped[str] = mapped_column(String(40))
    pv_kw: Mapped[float] = mapped_column(Double)
    temp_outdoor_c: Mapped[float] = mapped_column(Double)
    ghi_w_m2: Mapped[float] = mapped_column(Double)
    base_load_kw: Mapped[float | None] = mapped_column(Double)

    profile: Mapped[ProfileRow] = relationship(back_populates="points")


class RunRow(Base):
    """A run: the record of truth for the job queue (status, lease, attempts, progress).

    A worker owns a running run while ``lease_expires_at`` is in the future and
    ``lease_owner`` is its id; it renews the lease with every heartbeat. Finished runs
    keep their results when their fleet or profile is deleted (``SET NULL``).
    """

    __tablename__ = "runs"
    __table_args__ = (Index("ix_runs_status_lease", "status", "lease_expires_at"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    fleet_id: Mapped[int | None] = mapped_column(
        ForeignKey("fleets.id", ondelete="SET NULL"), index=True
    )
    profile_id: Mapped[int | None] = mapped_column(
        ForeignKey("profiles.id", ondelete="SET NULL"), index=True
    )
    fleet_name: Mapped[str] = mapped_column(String(200))
    profile_name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), default=RunStatus.QUEUED.value)
    privacy: Mapped[dict[str, Any]] = mapped_column(JSON)
    control: Mapped[dict[str, Any]] = mapped_column(JSON)
    accounting: Mapped[dict[str, Any]] = mapped_column(JSON)
    steps: Mapped[int] = mapped_column(Integer)
    n_buildings: Mapped[int] = mapped_column(Integer)
    progress_step: Mapped[int] = mapped_column(Integer, default=0)
    metrics: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    error: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_expires_at: Mapped[datetime | None] = mapped_column(_TZ)
    heartbeat_at: Mapped[datetime | None] = mapped_column(_TZ)
    enqueued_at: Mapped[datetime | None] = mapped_column(_TZ)
    created_at: Mapped[datetime] = mapped_column(_TZ)
    started_at: Mapped[datetime | None] = mapped_column(_TZ)
    finished_at: Mapped[datetime | None] = mapped_column(_TZ)


class RunResultRow(Base):
    """What a succeeded run produced; one row per run (the primary key makes a retried
    write replace, never duplicate).

    Attributes
    ----------
    timeseries : timeseries.csv columns (``dpflex.io.run_export.TIMESERIES_COLUMNS``)
    solver : per-step solver record: status, wall_s, objective, best_bound, gap
    building_ids : zlib-compressed JSON list of the building ids (exports survive the
        deletion of the fleet)
    hvac_on : zlib-compressed int8 (K, N) row-major
    temp_indoor_c : zlib-compressed float64 (K, N) row-major, temperature at the start
        of each step
    manifest_json : manifest.json text exactly as the run wrote it
    """

    __tablename__ = "run_results"

    run_id: Mapped[int] = mapped_column(
        ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True
    )
    steps: Mapped[int] = mapped_column(Integer)
    n_buildings: Mapped[int] = mapped_column(Integer)
    timeseries: Mapped[dict[str, Any]] = mapped_column(JSON)
    solver: Mapped[dict[str, Any]] = mapped_column(JSON)
    building_ids: Mapped[bytes] = mapped_column(LargeBinary)
    hvac_on: Mapped[bytes] = mapped_column(LargeBinary)
    temp_indoor_c: Mapped[bytes] = mapped_column(LargeBinary)
    manifest_json: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(_TZ)
