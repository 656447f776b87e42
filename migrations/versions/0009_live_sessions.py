"""Live sessions (docs/live.md): the session, the telemetry it recorded (building and
meter readings, each with its ``recorded_at``), its steps (claimed with a lease, decided
once), the commands it published (a monotonic sequence number) and its alarms; a privacy
spend belongs to a run or to a live session (``privacy_spends.live_session_id``, and its
``release_id`` may be null: a session's step spends without a release row).

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-24
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_TZ = sa.DateTime(timezone=True)
_REBUILT = ("privacy_spends",)


def _sqlite_sequences() -> dict[str, int]:
    """SQLite's autoincrement counters of the tables batch mode rebuilds (deleted ids
    must never come back)."""
    bind = op.get_bind()
    if bind.dialect.name != "sqlite":
        return {}
    rows = bind.execute(sa.text("SELECT name, seq FROM sqlite_sequence")).all()
    return {str(name): int(seq) for name, seq in rows if name in _REBUILT}


def _restore_sqlite_sequences(sequences: dict[str, int]) -> None:
    bind = op.get_bind()
    for name, seq in sequences.items():
        updated = bind.execute(sa.text("UPDATE sqlite_sequence SET seq = :seq WHERE name = :n"),
                               {"seq": seq, "n": name})
        if updated.rowcount == 0:
            bind.execute(sa.text("INSERT INTO sqlite_sequence (name, seq) VALUES (:n, :seq)"),
                         {"seq": seq, "n": name})


def _session_fk(table: str) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint(["session_id"], ["live_sessions.id"],
                                   name=op.f(f"fk_{table}_session_id_live_sessions"),
                                   ondelete="CASCADE")


def upgrade() -> None:  # noqa: PLR0915  one table after the other
    sequences = _sqlite_sequences()
    op.create_table(
        "live_sessions",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("organisation_id", sa.Integer(), nullable=False),
        sa.Column("fleet_id", sa.Integer(), nullable=True),
        sa.Column("fleet_name", sa.String(length=200), nullable=False),
        sa.Column("pv_source_id", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("mode", sa.String(length=16), nullable=False),
        sa.Column("step_minutes", sa.Integer(), nullable=False),
        sa.Column("start_at", _TZ, nullable=False),
        sa.Column("steps", sa.Integer(), nullable=False),
        sa.Column("speed", sa.Double(), nullable=True),
        sa.Column("wall_origin", _TZ, nullable=True),
        sa.Column("n_buildings", sa.Integer(), nullable=False),
        sa.Column("building_ids", sa.LargeBinary(), nullable=False),
        sa.Column("control", sa.JSON(), nullable=False),
        sa.Column("privacy", sa.JSON(), nullable=False),
        sa.Column("accounting", sa.JSON(), nullable=False),
        sa.Column("noise_kw", sa.LargeBinary(), nullable=False),
        sa.Column("public_steps", sa.LargeBinary(), nullable=False),
        sa.Column("deadline_s", sa.Double(), nullable=True),
        sa.Column("cutoff_offset_s", sa.Double(), nullable=False),
        sa.Column("stale_after_steps", sa.Integer(), nullable=False),
        sa.Column("offline_after_steps", sa.Integer(), nullable=False),
        sa.Column("command_ttl_s", sa.Double(), nullable=False),
        sa.Column("public_token_hash", sa.String(length=64), nullable=True),
        sa.Column("error", sa.JSON(), nullable=True),
        sa.Column("created_by", sa.Integer(), nullable=True),
        sa.Column("created_at", _TZ, nullable=False),
        sa.Column("stopped_at", _TZ, nullable=True),
        sa.ForeignKeyConstraint(["organisation_id"], ["organisations.id"],
                                name=op.f("fk_live_sessions_organisation_id_organisations")),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"],
                                name=op.f("fk_live_sessions_fleet_id_fleets"),
                                ondelete="SET NULL"),
        sa.ForeignKeyConstraint(["pv_source_id"], ["pv_sources.id"],
                                name=op.f("fk_live_sessions_pv_source_id_pv_sources")),
        sa.ForeignKeyConstraint(["created_by"], ["users.id"],
                                name=op.f("fk_live_sessions_created_by_users"),
                                ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_live_sessions")),
        sa.UniqueConstraint("public_token_hash",
                            name=op.f("uq_live_sessions_public_token_hash")),
        sqlite_autoincrement=True,
    )
    op.create_index(op.f("ix_live_sessions_organisation_id"), "live_sessions",
                    ["organisation_id"])
    op.create_index(op.f("ix_live_sessions_status"), "live_sessions", ["status"])

    op.create_table(
        "live_building_readings",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("building_id", sa.String(length=200), nullable=False),
        sa.Column("valid_at", _TZ, nullable=False),
        sa.Column("recorded_at", _TZ, nullable=False),
        sa.Column("temp_indoor_c", sa.Double(), nullable=False),
        sa.Column("hvac_on", sa.Integer(), nullable=True),
        _session_fk("live_building_readings"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_live_building_readings")),
        sa.UniqueConstraint(
            "session_id", "building_id", "valid_at",
            name=op.f("uq_live_building_readings_session_id_building_id_valid_at")),
    )
    op.create_index("ix_live_building_readings_session_recorded", "live_building_readings",
                    ["session_id", "recorded_at"])

    op.create_table(
        "live_meter_readings",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("valid_at", _TZ, nullable=False),
        sa.Column("recorded_at", _TZ, nullable=False),
        sa.Column("pv_kw", sa.Double(), nullable=False),
        sa.Column("temp_outdoor_c", sa.Double(), nullable=False),
        sa.Column("ghi_w_m2", sa.Double(), nullable=False),
        _session_fk("live_meter_readings"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_live_meter_readings")),
        sa.UniqueConstraint("session_id", "valid_at",
                            name=op.f("uq_live_meter_readings_session_id_valid_at")),
    )

    op.create_table(
        "live_steps",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("k", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("lease_owner", sa.String(length=200), nullable=True),
        sa.Column("lease_expires_at", _TZ, nullable=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("claimed_at", _TZ, nullable=False),
        sa.Column("decided_at", _TZ, nullable=True),
        sa.Column("decided_by", sa.String(length=32), nullable=True),
        sa.Column("worker_id", sa.String(length=200), nullable=True),
        sa.Column("deadline_met", sa.Boolean(), nullable=True),
        sa.Column("solve_wall_s", sa.Double(), nullable=True),
        sa.Column("cutoff_at", _TZ, nullable=False),
        sa.Column("plan", sa.LargeBinary(), nullable=True),
        sa.Column("plan_horizon_steps", sa.Integer(), nullable=True),
        sa.Column("temp_estimated_c", sa.LargeBinary(), nullable=True),
        sa.Column("hvac_on", sa.LargeBinary(), nullable=True),
        sa.Column("unit_status", sa.LargeBinary(), nullable=True),
        sa.Column("reference_planned_kw", sa.JSON(), nullable=True),
        sa.Column("forecast", sa.JSON(), nullable=True),
        sa.Column("released_reference_kw", sa.Double(), nullable=True),
        sa.Column("released_pv_kw", sa.Double(), nullable=True),
        sa.Column("fleet_power_kw", sa.Double(), nullable=True),
        sa.Column("units_fresh", sa.Integer(), nullable=True),
        sa.Column("units_stale", sa.Integer(), nullable=True),
        sa.Column("units_offline", sa.Integer(), nullable=True),
        sa.Column("meter_silent", sa.Boolean(), nullable=True),
        sa.Column("stats", sa.JSON(), nullable=True),
        sa.Column("error", sa.JSON(), nullable=True),
        _session_fk("live_steps"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_live_steps")),
        sa.UniqueConstraint("session_id", "k", name=op.f("uq_live_steps_session_id_k")),
    )
    op.create_index("ix_live_steps_status_lease", "live_steps", ["status", "lease_expires_at"])

    op.create_table(
        "live_commands",
        sa.Column("seq", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("command_id", sa.String(length=64), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("k", sa.Integer(), nullable=False),
        sa.Column("building_id", sa.String(length=200), nullable=False),
        sa.Column("hvac_on", sa.Integer(), nullable=False),
        sa.Column("valid_from", _TZ, nullable=False),
        sa.Column("valid_until", _TZ, nullable=False),
        sa.Column("created_at", _TZ, nullable=False),
        _session_fk("live_commands"),
        sa.PrimaryKeyConstraint("seq", name=op.f("pk_live_commands")),
        sa.UniqueConstraint("command_id", name=op.f("uq_live_commands_command_id")),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_live_commands_session_seq", "live_commands", ["session_id", "seq"])

    op.create_table(
        "live_alarms",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("k", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("building_id", sa.String(length=200), nullable=True),
        sa.Column("detail", sa.JSON(), nullable=True),
        sa.Column("raised_at", _TZ, nullable=False),
        _session_fk("live_alarms"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_live_alarms")),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_live_alarms_session_id_id", "live_alarms", ["session_id", "id"])

    with op.batch_alter_table("privacy_spends",
                              table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.add_column(sa.Column("live_session_id", sa.Integer(), nullable=True))
        batch.alter_column("release_id", existing_type=sa.Integer(), nullable=True)
        batch.create_unique_constraint(
            op.f("uq_privacy_spends_source_id_instant_utc_live_session_id"),
            ["source_id", "instant_utc", "live_session_id"])
    _restore_sqlite_sequences(sequences)


def downgrade() -> None:
    sequences = _sqlite_sequences()
    # the spends of live sessions have no release: they cannot be kept by 0008's schema
    op.execute("DELETE FROM privacy_spends WHERE live_session_id IS NOT NULL")
    with op.batch_alter_table("privacy_spends",
                              table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_constraint(op.f("uq_privacy_spends_source_id_instant_utc_live_session_id"),
                              type_="unique")
        batch.drop_column("live_session_id")
        batch.alter_column("release_id", existing_type=sa.Integer(), nullable=False)
    op.drop_index("ix_live_alarms_session_id_id", table_name="live_alarms")
    op.drop_table("live_alarms")
    op.drop_index("ix_live_commands_session_seq", table_name="live_commands")
    op.drop_table("live_commands")
    op.drop_index("ix_live_steps_status_lease", table_name="live_steps")
    op.drop_table("live_steps")
    op.drop_table("live_meter_readings")
    op.drop_index("ix_live_building_readings_session_recorded",
                  table_name="live_building_readings")
    op.drop_table("live_building_readings")
    op.drop_index(op.f("ix_live_sessions_status"), table_name="live_sessions")
    op.drop_index(op.f("ix_live_sessions_organisation_id"), table_name="live_sessions")
    op.drop_table("live_sessions")
    _restore_sqlite_sequences(sequences)
