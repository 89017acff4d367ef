"""Alembic's entry point for the site database: run with the connection realim.leaderboard.db hands it."""

from alembic import context
from sqlalchemy import Connection, create_engine

from realim.leaderboard.models import Base

config = context.config


def run() -> None:
    """Run the migrations on the given connection, or on `sqlalchemy.url` (for `alembic` run by hand)."""
    connection = config.attributes.get("connection")
    if connection is None:
        with create_engine(config.get_main_option("sqlalchemy.url") or "").begin() as conn:
            _migrate(conn)
    else:
        _migrate(connection)


def _migrate(connection: Connection) -> None:
    # batch mode: SQLite alters a table by copying it, which later migrations need for ALTER COLUMN
    context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


run()
