"""roles of accounts and the hash-chained audit log

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16 06:10:00

Existing accounts: ``admin`` becomes an administrator, every other account an experimenter
(before roles every account could do everything; an administrator hands out more with
``steerlab user role``). Existing audit rows are chained in id order.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    from backend.audit import entry_hash
    from backend.db import UTCDateTime

    with op.batch_alter_table("experimenters") as batch:
        batch.add_column(
            sa.Column("role", sa.String(length=16), nullable=False, server_default="experimenter")
        )
    op.execute("UPDATE experimenters SET role = 'administrator' WHERE username = 'admin'")
    with op.batch_alter_table("audit_log") as batch:
        batch.add_column(
            sa.Column("previous_hash", sa.String(length=64), nullable=False, server_default="")
        )
        batch.add_column(
            sa.Column("entry_hash", sa.String(length=64), nullable=False, server_default="")
        )
    chain = op.create_table(
        "audit_chain",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("length", sa.Integer(), nullable=False),
        sa.Column("last_hash", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    log = sa.table(
        "audit_log",
        sa.column("id", sa.Integer()),
        sa.column("at", UTCDateTime()),
        sa.column("actor", sa.String()),
        sa.column("action", sa.String()),
        sa.column("target", sa.String()),
        sa.column("detail", sa.JSON()),
        sa.column("previous_hash", sa.String()),
        sa.column("entry_hash", sa.String()),
    )
    connection = op.get_bind()
    previous, count = "", 0
    rows = connection.execute(
        sa.select(
            log.c.id, log.c.at, log.c.actor, log.c.action, log.c.target, log.c.detail
        ).order_by(log.c.id)
    ).all()
    for row in rows:
        digest = entry_hash(previous, row.at, row.actor, row.action, row.target, row.detail)
        connection.execute(
            log.update().where(log.c.id == row.id).values(previous_hash=previous, entry_hash=digest)
        )
        previous, count = digest, count + 1
    op.bulk_insert(chain, [{"id": 1, "length": count, "last_hash": previous}])


def downgrade() -> None:
    op.drop_table("audit_chain")
    with op.batch_alter_table("audit_log") as batch:
        batch.drop_column("entry_hash")
        batch.drop_column("previous_hash")
    with op.batch_alter_table("experimenters") as batch:
        batch.drop_column("role")
