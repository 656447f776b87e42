"""Compressor protection's organisation defaults: the minimum on and off time and the
maximum starts per hour of every unit whose fleet row gives none and whose run's control
says none (all optional; NULL: no default, so no limit).

Revision ID: 0010
Revises: 0008
Create Date: 2026-12-24
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_COLUMNS = ("compressor_min_on_minutes", "compressor_min_off_minutes",
            "compressor_max_starts_per_hour")


def upgrade() -> None:
    # plain ALTER TABLE ... ADD COLUMN (no table rebuild)
    for name in _COLUMNS:
        op.add_column("organisations", sa.Column(name, sa.Double(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("organisations") as batch:
        for name in reversed(_COLUMNS):
            batch.drop_column(name)
