"""Compressor protection's organisation defaults: the minimum on and off time and the
maximum starts per hour of every unit whose fleet row gives none and whose run's control
says none (all optional; NULL: no default, so no limit). Also a fleet's optional
per-building ``max_starts_per_hour``, and the lease of a fleet-fit job (its worker's id,
when the lease expires, the attempts so far), so that the reaper can re-queue or fail a
fit whose worker died, as it does for runs.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-24
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_COLUMNS = ("compressor_min_on_minutes", "compressor_min_off_minutes",
            "compressor_max_starts_per_hour")


_TZ = sa.DateTime(timezone=True)


def upgrade() -> None:
    # plain ALTER TABLE ... ADD COLUMN (no table rebuild)
    for name in _COLUMNS:
        op.add_column("organisations", sa.Column(name, sa.Double(), nullable=True))
    op.add_column("buildings", sa.Column("max_starts_per_hour", sa.Double(), nullable=True))
    op.add_column("fleet_fits", sa.Column("lease_owner", sa.String(length=200),
                                          nullable=True))
    op.add_column("fleet_fits", sa.Column("lease_expires_at", _TZ, nullable=True))
    op.add_column("fleet_fits", sa.Column("attempts", sa.Integer(), nullable=False,
                                          server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("fleet_fits") as batch:
        for name in ("attempts", "lease_expires_at", "lease_owner"):
            batch.drop_column(name)
    with op.batch_alter_table("buildings") as batch:
        batch.drop_column("max_starts_per_hour")
    with op.batch_alter_table("organisations") as batch:
        for name in reversed(_COLUMNS):
            batch.drop_column(name)
