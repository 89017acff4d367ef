"""The follow-ahead board: each phase's switch for it, and each result's follow-ahead figures.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-18
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Add phases.followahead (existing phases get the board) and results.followahead (existing results: none)."""
    with op.batch_alter_table("phases") as batch:
        batch.add_column(sa.Column("followahead", sa.Boolean, nullable=False, server_default=sa.true()))
    with op.batch_alter_table("results") as batch:
        batch.add_column(sa.Column("followahead", sa.JSON, nullable=True))


def downgrade() -> None:
    """Drop both columns."""
    with op.batch_alter_table("results") as batch:
        batch.drop_column("followahead")
    with op.batch_alter_table("phases") as batch:
        batch.drop_column("followahead")
