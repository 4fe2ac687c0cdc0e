"""Performance bonuses: what each participant earned under their experiment's bonus rule.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-21 01:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "bonuses",
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("experiment_id", sa.Integer(), nullable=False),
        sa.Column("condition_id", sa.Integer(), nullable=False),
        sa.Column("rule_version", sa.String(length=12), nullable=False),
        sa.Column("amount", sa.String(length=16), nullable=False),
        sa.Column("currency", sa.String(length=3), nullable=False),
        sa.Column("goals", sa.Integer(), nullable=False),
        sa.Column("final", sa.Boolean(), nullable=False),
        sa.Column("computed_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"]),
        sa.ForeignKeyConstraint(["experiment_id"], ["experiments.id"]),
        sa.ForeignKeyConstraint(["condition_id"], ["conditions.id"]),
        sa.PrimaryKeyConstraint("participant_id"),
    )
    op.create_index("ix_bonuses_experiment_id", "bonuses", ["experiment_id"])


def downgrade() -> None:
    op.drop_index("ix_bonuses_experiment_id", table_name="bonuses")
    op.drop_table("bonuses")
