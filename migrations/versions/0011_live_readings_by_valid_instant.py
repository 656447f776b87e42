"""Live building readings by their valid instant: an index on (session_id, valid_at), so
that a step's decision input (each building's last reading within its window of valid
instants, recorded by the cut-off) seeks the window instead of walking every reading the
session has recorded so far (whose number grows by the fleet's size every step).

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-25
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_INDEX = "ix_live_building_readings_session_valid"


def upgrade() -> None:
    op.create_index(_INDEX, "live_building_readings", ["session_id", "valid_at"])


def downgrade() -> None:
    op.drop_index(_INDEX, table_name="live_building_readings")
