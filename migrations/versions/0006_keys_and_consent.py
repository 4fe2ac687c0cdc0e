"""The physical key of each press, and what each participant consented to.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-16 16:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("feedback") as table:
        table.add_column(sa.Column("code", sa.String(length=32), nullable=True))
    with op.batch_alter_table("participants") as table:
        table.add_column(sa.Column("consent_version", sa.Integer(), nullable=True))
        table.add_column(sa.Column("consent_sha256", sa.String(length=64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("participants") as table:
        table.drop_column("consent_sha256")
        table.drop_column("consent_version")
    with op.batch_alter_table("feedback") as table:
        table.drop_column("code")
