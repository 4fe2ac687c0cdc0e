"""A press is a press in every layer: the table ``feedback`` becomes ``presses`` and the
credits' ``feedback_seq`` becomes ``press_seq``. Rows and their ids are kept.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-20 21:30:00
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD_TABLE, NEW_TABLE = "feedback", "presses"
OLD_COLUMN, NEW_COLUMN = "feedback_seq", "press_seq"


def upgrade() -> None:
    op.rename_table(OLD_TABLE, NEW_TABLE)
    with op.batch_alter_table("credits") as table:
        table.alter_column(OLD_COLUMN, new_column_name=NEW_COLUMN)


def downgrade() -> None:
    with op.batch_alter_table("credits") as table:
        table.alter_column(NEW_COLUMN, new_column_name=OLD_COLUMN)
    op.rename_table(NEW_TABLE, OLD_TABLE)
