"""Releases and the privacy budget ledger: the organisation's budget (epsilon per any
24-hour window, unset: no releases) and delta, one ledger per organisation and profile
data fingerprint, one row per release with its public snapshot and its spend.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_TZ = sa.DateTime(timezone=True)


def upgrade() -> None:
    # plain ALTER TABLE ... ADD COLUMN (no table rebuild, so SQLite keeps its counters)
    op.add_column(
        "organisations", sa.Column("privacy_budget_epsilon_per_day", sa.Double(), nullable=True)
    )
    op.add_column(
        "organisations",
        sa.Column("privacy_delta", sa.Double(), nullable=False, server_default="1e-06"),
    )
    op.create_table(
        "privacy_ledgers",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("organisation_id", sa.Integer(), nullable=False),
        sa.Column("data_fingerprint", sa.String(length=64), nullable=False),
        sa.Column("created_at", _TZ, nullable=False),
        sa.ForeignKeyConstraint(
            ["organisation_id"],
            ["organisations.id"],
            name=op.f("fk_privacy_ledgers_organisation_id_organisations"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_privacy_ledgers")),
        sa.UniqueConstraint(
            "organisation_id",
            "data_fingerprint",
            name=op.f("uq_privacy_ledgers_organisation_id_data_fingerprint"),
        ),
        sqlite_autoincrement=True,
    )
    op.create_index(
        op.f("ix_privacy_ledgers_organisation_id"), "privacy_ledgers", ["organisation_id"]
    )
    op.create_table(
        "releases",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("organisation_id", sa.Integer(), nullable=False),
        sa.Column("ledger_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.Column("profile_id", sa.Integer(), nullable=True),
        sa.Column("data_fingerprint", sa.String(length=64), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("created_by", sa.Integer(), nullable=True),
        sa.Column("created_by_actor", sa.String(length=400), nullable=False),
        sa.Column("created_at", _TZ, nullable=False),
        sa.Column("revoked_at", _TZ, nullable=True),
        sa.Column("mechanism", sa.String(length=16), nullable=False),
        sa.Column("steps", sa.Integer(), nullable=False),
        sa.Column("t_step_h", sa.Double(), nullable=False),
        sa.Column("epsilon_per_step", sa.Double(), nullable=False),
        sa.Column("rho_per_step", sa.Double(), nullable=False),
        sa.Column("delta_per_step", sa.Double(), nullable=True),
        sa.Column("epsilon_per_day", sa.Double(), nullable=False),
        sa.Column("step_starts", sa.JSON(), nullable=False),
        sa.Column("timestamps", sa.JSON(), nullable=False),
        sa.Column("reference_kw", sa.JSON(), nullable=False),
        sa.Column("privacy", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["organisation_id"],
            ["organisations.id"],
            name=op.f("fk_releases_organisation_id_organisations"),
        ),
        sa.ForeignKeyConstraint(
            ["ledger_id"],
            ["privacy_ledgers.id"],
            name=op.f("fk_releases_ledger_id_privacy_ledgers"),
        ),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.id"], name=op.f("fk_releases_run_id_runs"), ondelete="SET NULL"
        ),
        sa.ForeignKeyConstraint(
            ["profile_id"],
            ["profiles.id"],
            name=op.f("fk_releases_profile_id_profiles"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["created_by"],
            ["users.id"],
            name=op.f("fk_releases_created_by_users"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_releases")),
        sa.UniqueConstraint("token_hash", name=op.f("uq_releases_token_hash")),
        sqlite_autoincrement=True,
    )
    for column in ("organisation_id", "ledger_id", "run_id", "profile_id"):
        op.create_index(op.f(f"ix_releases_{column}"), "releases", [column])


def downgrade() -> None:
    for column in ("profile_id", "run_id", "ledger_id", "organisation_id"):
        op.drop_index(op.f(f"ix_releases_{column}"), table_name="releases")
    op.drop_table("releases")
    op.drop_index(op.f("ix_privacy_ledgers_organisation_id"), table_name="privacy_ledgers")
    op.drop_table("privacy_ledgers")
    with op.batch_alter_table(
        "organisations", table_kwargs={"sqlite_autoincrement": True}
    ) as batch:
        batch.drop_column("privacy_delta")
        batch.drop_column("privacy_budget_epsilon_per_day")
