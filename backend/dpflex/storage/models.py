"""SQLAlchemy 2 models: organisations and their users, credentials (browser sessions,
API keys, one-time sign-in links) and audit log; fleets with buildings, profiles with
points, runs and results, each owned by one organisation.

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
    BigInteger,
    Boolean,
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

# the roles, scopes, statuses and their moves are the core's (defined once)
from dpflex.core.roles import Role as Role
from dpflex.core.roles import Scope as Scope
from dpflex.core.run_lifecycle import ACTIVE_STATUSES as ACTIVE_STATUSES
from dpflex.core.run_lifecycle import RunStatus as RunStatus
from dpflex.storage.utc_datetime import UtcDateTime

NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


#: every datetime column: aware UTC in and out (naive datetimes are refused)
_TZ = UtcDateTime()


#: The delta of an organisation's ledger until an admin sets another [-].
DEFAULT_PRIVACY_DELTA = 1e-6

#: The organisation the migration moves existing objects into and ``dpflex serve``
#: creates the first admin of.
LOCAL_ORGANISATION = "Local"


class OrganisationRow(Base):
    """An organisation: owns fleets, profiles and runs; its users see only its objects."""

    __tablename__ = "organisations"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[datetime] = mapped_column(_TZ)
    #: the most epsilon (at ``privacy_delta``) that all releases of one PV source may
    #: spend together in any 24-hour window of its instants [-]; None: not set, nothing
    #: can be released
    privacy_budget_epsilon_per_day: Mapped[float | None] = mapped_column(Double)
    #: the delta of the budget: a window's spends are composed (PLD) at this delta [-]
    privacy_delta: Mapped[float] = mapped_column(Double, default=DEFAULT_PRIVACY_DELTA,
                                                 server_default=str(DEFAULT_PRIVACY_DELTA))
    #: compressor protection's defaults for units whose fleet row and run give none: the
    #: minimum on and off time [min] and the most starts per hour [1/h]; None: no default
    compressor_min_on_minutes: Mapped[float | None] = mapped_column(Double)
    compressor_min_off_minutes: Mapped[float | None] = mapped_column(Double)
    compressor_max_starts_per_hour: Mapped[float | None] = mapped_column(Double)


class UserRow(Base):
    """A person who signs in. ``email`` is stored lower-case; ``password_hash`` is an
    Argon2id PHC string, None until a password is set (the first-run admin signs in with
    a one-time link)."""

    __tablename__ = "users"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    email: Mapped[str] = mapped_column(String(320), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    password_hash: Mapped[str | None] = mapped_column(String(300))
    password_changed_at: Mapped[datetime | None] = mapped_column(_TZ)
    created_at: Mapped[datetime] = mapped_column(_TZ)


class SessionRow(Base):
    """A browser session: the cookie holds the token, the row only its SHA-256.
    ``csrf_token`` is what the page sends back in the ``X-CSRF-Token`` header."""

    __tablename__ = "sessions"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"),
                                         index=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(_TZ)
    expires_at: Mapped[datetime] = mapped_column(_TZ)
    last_seen_at: Mapped[datetime] = mapped_column(_TZ)


class SignInLinkRow(Base):
    """A one-time sign-in link (first run): the SHA-256 of its token, used at most once."""

    __tablename__ = "signin_links"

    token_hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"),
                                         index=True)
    created_at: Mapped[datetime] = mapped_column(_TZ)
    expires_at: Mapped[datetime] = mapped_column(_TZ)
    used_at: Mapped[datetime | None] = mapped_column(_TZ)


class ApiKeyRow(Base):
    """An API key ``dpf_<id>_<secret>``: ``id`` is public (shown in lists), the row keeps
    only the SHA-256 of the secret (>= 128 random bits, so a fast hash is enough)."""

    __tablename__ = "api_keys"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"),
                                         index=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    scope: Mapped[str] = mapped_column(String(16))
    secret_hash: Mapped[str] = mapped_column(String(64))
    label: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(_TZ)
    expires_at: Mapped[datetime | None] = mapped_column(_TZ)
    last_used_at: Mapped[datetime | None] = mapped_column(_TZ)
    revoked_at: Mapped[datetime | None] = mapped_column(_TZ)


class SignInFailureRow(Base):
    """One failed sign-in, counted per ``bucket`` (``email:<sha256>`` or ``addr:<ip>``)
    to throttle guessing across processes."""

    __tablename__ = "signin_failures"
    __table_args__ = (Index("ix_signin_failures_bucket_created_at", "bucket", "created_at"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    bucket: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(_TZ)


class AuditRow(Base):
    """Who did what, when: sign-in, key created/revoked, upload, run, cancel, delete.

    ``actor`` is kept as text (the e-mail, and the key id when a key was used), so the
    record survives the deletion of the user."""

    __tablename__ = "audit_log"
    __table_args__ = (Index("ix_audit_log_organisation_id_id", "organisation_id", "id"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int | None] = mapped_column(ForeignKey("organisations.id"))
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    actor: Mapped[str] = mapped_column(String(400))
    action: Mapped[str] = mapped_column(String(40))
    target: Mapped[str | None] = mapped_column(String(200))
    detail: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    client_addr: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(_TZ)


class FleetRow(Base):
    """An uploaded fleet. ``key`` is set for fixed fleets such as the demo's ("demo"),
    unique within the organisation. ``stored_bytes``: the uploaded file's size."""

    __tablename__ = "fleets"
    __table_args__ = (UniqueConstraint("organisation_id", "key"),
                      {"sqlite_autoincrement": True})  # never reuse a deleted id

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    key: Mapped[str | None] = mapped_column(String(64))
    stored_bytes: Mapped[int] = mapped_column(BigInteger, default=0)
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
    """One building of a fleet (docs/formats.md, Fleet CSV), in file order (``position``)."""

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
    # compressor protection (NULL: not given; see dpflex.core.compressor)
    min_on_minutes: Mapped[float | None] = mapped_column(Double, nullable=True)
    min_off_minutes: Mapped[float | None] = mapped_column(Double, nullable=True)
    hvac_on_initial: Mapped[float | None] = mapped_column(Double, nullable=True)
    spell_initial_minutes: Mapped[float | None] = mapped_column(Double, nullable=True)
    max_starts_per_hour: Mapped[float | None] = mapped_column(Double, nullable=True)

    fleet: Mapped[FleetRow] = relationship(back_populates="buildings")


class PvSourceRow(Base):
    """A PV source (a site, a meter, a feeder's households) declared by an admin: its
    profiles share one privacy ledger (``privacy_spends``).

    Attributes
    ----------
    sensitivity_kw : Delta Q, the most one household can change the source's PV in one
        step [kW]; None until an admin sets it (nothing of the source can be released)
    latitude, longitude : where the source is [degrees], both or neither
    is_default : the organisation's default source (profiles join it unless they name
        another); one per organisation
    """

    __tablename__ = "pv_sources"
    __table_args__ = (UniqueConstraint("organisation_id", "name"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    sensitivity_kw: Mapped[float | None] = mapped_column(Double)
    latitude: Mapped[float | None] = mapped_column(Double)
    longitude: Mapped[float | None] = mapped_column(Double)
    is_default: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(_TZ)


class ProfileRow(Base):
    """An uploaded PV and weather profile (``key`` and ``stored_bytes`` as for fleets) of
    one PV source."""

    __tablename__ = "profiles"
    __table_args__ = (UniqueConstraint("organisation_id", "key"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    pv_source_id: Mapped[int] = mapped_column(ForeignKey("pv_sources.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    key: Mapped[str | None] = mapped_column(String(64))
    stored_bytes: Mapped[int] = mapped_column(BigInteger, default=0)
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
    ``stored_bytes`` is the size of its stored result (0 until it succeeded). The JSON
    columns ``privacy``, ``control``, ``accounting`` and ``metrics`` are read and written
    through their codecs (:mod:`dpflex.storage.records`).
    """

    __tablename__ = "runs"
    __table_args__ = (Index("ix_runs_status_lease", "status", "lease_expires_at"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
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
    stored_bytes: Mapped[int] = mapped_column(BigInteger, default=0)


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


class ReleaseRow(Base):
    """A release of a run's reference: the public snapshot (timestamps and
    ``reference_kw`` only, plus the public privacy figures) and what it spent on its PV
    source's ledger. The public link's token is kept as its SHA-256 only. A release
    outlives its run and profile (``SET NULL``); revoking it ends the link, not the spend.

    Attributes
    ----------
    pv_source_id : the source whose ledger it spends on
    step_starts : UTC ISO 8601 start of each step it covers (the ledger's instants)
    timestamps : the steps' timestamps as the profile gave them (public)
    reference_kw : the released reference [kW]
    epsilon_per_step : pure epsilon of one step against the source's Delta Q at release
        time [-] (Laplace: Delta Q / b; Gaussian: the PLD epsilon of one step at the
        organisation's delta)
    rho_per_step : zCDP budget of one step [-]
    delta_per_step : the organisation's delta for a Gaussian release [-]; None for Laplace
    epsilon_per_day : the PLD epsilon of this release alone over its fullest 24-hour
        window [-]
    new_instants : instants this release spent on (0: the run's draw was released before)
    spend : the per-instant spend and the fullest 24-hour window of the source's ledger
        after it (PLD and basic composition), as the release answer states them
    privacy : the public privacy figures (:data:`dpflex.io.release_export.PRIVACY_FIELDS`)
    """

    __tablename__ = "releases"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    pv_source_id: Mapped[int] = mapped_column(ForeignKey("pv_sources.id"), index=True)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="SET NULL"),
                                               index=True)
    profile_id: Mapped[int | None] = mapped_column(
        ForeignKey("profiles.id", ondelete="SET NULL"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_by_actor: Mapped[str] = mapped_column(String(400))
    created_at: Mapped[datetime] = mapped_column(_TZ)
    revoked_at: Mapped[datetime | None] = mapped_column(_TZ)
    mechanism: Mapped[str] = mapped_column(String(16))
    steps: Mapped[int] = mapped_column(Integer)
    t_step_h: Mapped[float] = mapped_column(Double)
    epsilon_per_step: Mapped[float] = mapped_column(Double)
    rho_per_step: Mapped[float] = mapped_column(Double)
    delta_per_step: Mapped[float | None] = mapped_column(Double)
    epsilon_per_day: Mapped[float] = mapped_column(Double)
    step_starts: Mapped[list[str]] = mapped_column(JSON)
    timestamps: Mapped[list[str]] = mapped_column(JSON)
    reference_kw: Mapped[list[float]] = mapped_column(JSON)
    new_instants: Mapped[int] = mapped_column(Integer, default=0)
    spend: Mapped[dict[str, Any]] = mapped_column(JSON)
    privacy: Mapped[dict[str, Any]] = mapped_column(JSON)


class PrivacySpendRow(Base):
    """What one draw of noise spent at one instant of a PV source: the ledger.

    One row per (source, instant, run): a run is one draw of noise, so releasing it again
    adds nothing. Revoked releases keep their spends (what was published stays spent).

    Attributes
    ----------
    instant_utc : the step's start, UTC
    run_id : the run whose noise was released there (no foreign key: the draw stays
        spent when the run is deleted; run ids are never reused); None for a live
        session's spend, and for a release whose run was deleted before the ledger was
        kept per instant (each such release counts as its own draw)
    release_id : the release that first spent it (None: a live session's step)
    live_session_id : the live session whose step released it (docs/live.md)
    mechanism : ``"laplace"`` or ``"gaussian"``
    noise_scale_kw : the draw's noise scale b (Laplace) or sigma (Gaussian) [kW]; the
        epsilon is computed from it against the source's Delta Q at each check
    """

    __tablename__ = "privacy_spends"
    __table_args__ = (UniqueConstraint("source_id", "instant_utc", "run_id"),
                      UniqueConstraint("source_id", "instant_utc", "live_session_id"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    source_id: Mapped[int] = mapped_column(ForeignKey("pv_sources.id"))
    instant_utc: Mapped[datetime] = mapped_column(_TZ)
    run_id: Mapped[int | None] = mapped_column(Integer)
    release_id: Mapped[int | None] = mapped_column(ForeignKey("releases.id"), index=True)
    #: the live session whose step released its reference there (no foreign key, as
    #: ``run_id``: the spend stays when the session is deleted); a spend belongs to a run
    #: (through its release) or to a live session
    live_session_id: Mapped[int | None] = mapped_column(Integer)
    mechanism: Mapped[str] = mapped_column(String(16))
    noise_scale_kw: Mapped[float] = mapped_column(Double)
    created_at: Mapped[datetime] = mapped_column(_TZ)


class FleetFitRow(Base):
    """A job fitting a fleet from thermostat telemetry (``POST /api/fleets/fit``): the
    telemetry CSV as uploaded (validated before the row is stored; cleared when the job
    ends), the stored profile whose weather it uses, the options, ``status``
    (:class:`RunStatus` values: queued, running, succeeded, failed), the progress
    (buildings fitted of ``progress_total``), the full fit report and the fleet stored
    from it."""

    __tablename__ = "fleet_fits"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    file_name: Mapped[str | None] = mapped_column(String(300))
    sha256: Mapped[str] = mapped_column(String(64))
    telemetry: Mapped[bytes | None] = mapped_column(LargeBinary)
    profile_id: Mapped[int | None] = mapped_column(
        ForeignKey("profiles.id", ondelete="SET NULL"))
    options: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16))
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer)
    report: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    error: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    fleet_id: Mapped[int | None] = mapped_column(ForeignKey("fleets.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(_TZ)
    finished_at: Mapped[datetime | None] = mapped_column(_TZ)
    #: the lease of the worker fitting it (like a run's: renewed by a heartbeat; the
    #: reaper re-queues or fails a running fit whose lease expired or whose worker died)
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_expires_at: Mapped[datetime | None] = mapped_column(_TZ)
    attempts: Mapped[int] = mapped_column(Integer, default=0, server_default="0")


class LiveSessionStatus(enum.StrEnum):
    """A live session's state (docs/live.md, The session)."""

    SCHEDULED = "scheduled"
    RUNNING = "running"
    STOPPED = "stopped"
    BUDGET_EXHAUSTED = "budget_exhausted"
    FAILED = "failed"


class LiveStepStatus(enum.StrEnum):
    """A live step: claimed (``deciding``, under a lease), then decided once, or missed
    (its end passed before any worker decided it), or failed."""

    DECIDING = "deciding"
    DECIDED = "decided"
    MISSED = "missed"
    FAILED = "failed"


class LiveSessionRow(Base):
    """A live session (docs/live.md): a stored fleet operated step by step against the
    private reference of a PV source.

    Attributes
    ----------
    status : :class:`LiveSessionStatus` value
    mode : ``"shadow"`` (no command sent) or ``"dispatch"``
    start_at : t_0, UTC, aligned to the step
    speed, wall_origin : a simulated clock runs ``speed`` times the wall clock from the
        wall instant ``wall_origin`` (None: the wall clock)
    building_ids : zlib-compressed JSON list of the fleet's building ids, in fleet order
    privacy : the calibrated spec's record and the source's location
        (``dpflex.storage.records.PRIVACY``)
    noise_kw : zlib-compressed float64 (K,) noise draws, drawn at creation (0 at public
        steps); private
    public_steps : zlib-compressed int8 (K,) 1 where the step is public
    public_token_hash : SHA-256 of the public link's token (None: no link)
    """

    __tablename__ = "live_sessions"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id"), index=True)
    fleet_id: Mapped[int | None] = mapped_column(ForeignKey("fleets.id", ondelete="SET NULL"))
    fleet_name: Mapped[str] = mapped_column(String(200))
    pv_source_id: Mapped[int] = mapped_column(ForeignKey("pv_sources.id"))
    status: Mapped[str] = mapped_column(String(20), index=True)
    mode: Mapped[str] = mapped_column(String(16))
    step_minutes: Mapped[int] = mapped_column(Integer)
    start_at: Mapped[datetime] = mapped_column(_TZ)
    steps: Mapped[int] = mapped_column(Integer)
    speed: Mapped[float | None] = mapped_column(Double)
    wall_origin: Mapped[datetime | None] = mapped_column(_TZ)
    n_buildings: Mapped[int] = mapped_column(Integer)
    building_ids: Mapped[bytes] = mapped_column(LargeBinary)
    control: Mapped[dict[str, Any]] = mapped_column(JSON)
    privacy: Mapped[dict[str, Any]] = mapped_column(JSON)
    accounting: Mapped[dict[str, Any]] = mapped_column(JSON)
    noise_kw: Mapped[bytes] = mapped_column(LargeBinary)
    public_steps: Mapped[bytes] = mapped_column(LargeBinary)
    deadline_s: Mapped[float | None] = mapped_column(Double)
    cutoff_offset_s: Mapped[float] = mapped_column(Double)
    stale_after_steps: Mapped[int] = mapped_column(Integer)
    offline_after_steps: Mapped[int] = mapped_column(Integer)
    command_ttl_s: Mapped[float] = mapped_column(Double)
    public_token_hash: Mapped[str | None] = mapped_column(String(64), unique=True)
    error: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(_TZ)
    stopped_at: Mapped[datetime | None] = mapped_column(_TZ)


class LiveBuildingReadingRow(Base):
    """A building's reading: the indoor temperature at ``valid_at`` and the state its unit
    was in then; ``recorded_at`` is the session's time when it arrived."""

    __tablename__ = "live_building_readings"
    __table_args__ = (UniqueConstraint("session_id", "building_id", "valid_at"),
                      Index("ix_live_building_readings_session_recorded", "session_id",
                            "recorded_at"),
                      Index("ix_live_building_readings_session_valid", "session_id",
                            "valid_at"))

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("live_sessions.id", ondelete="CASCADE"))
    building_id: Mapped[str] = mapped_column(String(200))
    valid_at: Mapped[datetime] = mapped_column(_TZ)
    recorded_at: Mapped[datetime] = mapped_column(_TZ)
    temp_indoor_c: Mapped[float] = mapped_column(Double)
    hvac_on: Mapped[int | None] = mapped_column(Integer)


class LiveMeterReadingRow(Base):
    """The PV meter's row of the step starting at ``valid_at``: the step's means."""

    __tablename__ = "live_meter_readings"
    __table_args__ = (UniqueConstraint("session_id", "valid_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("live_sessions.id", ondelete="CASCADE"))
    valid_at: Mapped[datetime] = mapped_column(_TZ)
    recorded_at: Mapped[datetime] = mapped_column(_TZ)
    pv_kw: Mapped[float] = mapped_column(Double)
    temp_outdoor_c: Mapped[float] = mapped_column(Double)
    ghi_w_m2: Mapped[float] = mapped_column(Double)


class LiveStepRow(Base):
    """One step of a live session: claimed by inserting it (unique on session and k)
    under a lease, decided once.

    Attributes
    ----------
    status : :class:`LiveStepStatus` value
    lease_owner, lease_expires_at : the worker deciding it and until when (wall clock)
    attempts : how many workers claimed it
    decided_by : the path that decided it (``miqp``, ``shifted``, ``greedy``)
    worker_id : the worker that committed the decision
    deadline_met : the MIQP decided within the deadline
    cutoff_at : c_k, session time
    plan : zlib float64 (N, plan_horizon_steps), the decided plan (None: none)
    temp_estimated_c : zlib float64 (N,), each unit's estimated temperature at t_k
    hvac_on : zlib int8 (N,), the decision
    unit_status : zlib int8 (N,), 0 fresh, 1 stale, 2 offline
    reference_planned_kw : (H,) the reference the controller planned on [kW]
    forecast : the forecast issued at t_k (pv_kw, temp_outdoor_c, ghi_w_m2, each (H,))
    released_reference_kw, released_pv_kw : the reference released for step k-1 and the
        meter's PV it was released from [kW] (None: nothing released)
    fleet_power_kw : sum of P_j u_j of the decision [kW]
    meter_silent : the meter's row of step k-1 had not arrived by the cut-off
    """

    __tablename__ = "live_steps"
    __table_args__ = (UniqueConstraint("session_id", "k"),
                      Index("ix_live_steps_status_lease", "status", "lease_expires_at"))

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("live_sessions.id", ondelete="CASCADE"))
    k: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16))
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_expires_at: Mapped[datetime | None] = mapped_column(_TZ)
    attempts: Mapped[int] = mapped_column(Integer, default=1)
    claimed_at: Mapped[datetime] = mapped_column(_TZ)
    decided_at: Mapped[datetime | None] = mapped_column(_TZ)
    decided_by: Mapped[str | None] = mapped_column(String(32))
    worker_id: Mapped[str | None] = mapped_column(String(200))
    deadline_met: Mapped[bool | None] = mapped_column(Boolean)
    solve_wall_s: Mapped[float | None] = mapped_column(Double)
    cutoff_at: Mapped[datetime] = mapped_column(_TZ)
    plan: Mapped[bytes | None] = mapped_column(LargeBinary)
    plan_horizon_steps: Mapped[int | None] = mapped_column(Integer)
    temp_estimated_c: Mapped[bytes | None] = mapped_column(LargeBinary)
    hvac_on: Mapped[bytes | None] = mapped_column(LargeBinary)
    unit_status: Mapped[bytes | None] = mapped_column(LargeBinary)
    reference_planned_kw: Mapped[list[float] | None] = mapped_column(JSON)
    forecast: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    released_reference_kw: Mapped[float | None] = mapped_column(Double)
    released_pv_kw: Mapped[float | None] = mapped_column(Double)
    fleet_power_kw: Mapped[float | None] = mapped_column(Double)
    units_fresh: Mapped[int | None] = mapped_column(Integer)
    units_stale: Mapped[int | None] = mapped_column(Integer)
    units_offline: Mapped[int | None] = mapped_column(Integer)
    meter_silent: Mapped[bool | None] = mapped_column(Boolean)
    stats: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    error: Mapped[dict[str, Any] | None] = mapped_column(JSON)


class LiveCommandRow(Base):
    """One command to one unit for one step; ``seq`` grows with every command written
    (``GET /api/live/{id}/commands?since=N``), ``command_id`` is a function of (session,
    k, building)."""

    __tablename__ = "live_commands"
    __table_args__ = (Index("ix_live_commands_session_seq", "session_id", "seq"),
                      {"sqlite_autoincrement": True})

    seq: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    command_id: Mapped[str] = mapped_column(String(64), unique=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("live_sessions.id", ondelete="CASCADE"))
    k: Mapped[int] = mapped_column(Integer)
    building_id: Mapped[str] = mapped_column(String(200))
    hvac_on: Mapped[int] = mapped_column(Integer)
    valid_from: Mapped[datetime] = mapped_column(_TZ)
    valid_until: Mapped[datetime] = mapped_column(_TZ)
    created_at: Mapped[datetime] = mapped_column(_TZ)


class LiveAlarmRow(Base):
    """Something the operator should see: a unit offline, the meter silent, a deadline
    missed, the budget exhausted, a step missed or failed."""

    __tablename__ = "live_alarms"
    __table_args__ = (Index("ix_live_alarms_session_id_id", "session_id", "id"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("live_sessions.id", ondelete="CASCADE"))
    k: Mapped[int | None] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(32))
    building_id: Mapped[str | None] = mapped_column(String(200))
    detail: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    raised_at: Mapped[datetime] = mapped_column(_TZ)
