"""Compressor protection: each building's minimum on and off time and the state its unit
starts a run in (all optional; NULL: the organisation's default, OFF, nothing locked).

Revision ID: 0006
Revises: 0004
Create Date: 2026-12-24
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_COLUMNS = ("min_on_minutes", "min_off_minutes", "hvac_on_initial", "spell_initial_minutes")


def upgrade() -> None:
    # plain ALTER TABLE ... ADD COLUMN (no table rebuild)
    for name in _COLUMNS:
        op.add_column("buildings", sa.Column(name, sa.Double(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("buildings") as batch:
        for name in reversed(_COLUMNS):
            batch.drop_column(name)
