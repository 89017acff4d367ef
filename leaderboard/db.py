"""Connections to the site's database and its migrations (Alembic, from the first version).

SQLite runs in WAL mode (readers never wait for the one writer) with a busy timeout. A write transaction that
first reads and then decides (a quota check, then an insert) must hold the write lock from its start, or two
of them could both pass the check: `write_session` opens it with `BEGIN IMMEDIATE` on SQLite; on PostgreSQL the
same code locks the rows it reads (`SELECT ... FOR UPDATE`, a no-op in SQLite's compiler).

PostgreSQL is reached through psycopg 3 (`postgresql+psycopg://USER:PASSWORD@HOST:PORT/NAME`, or a unix socket:
`postgresql+psycopg://USER@/NAME?host=/run/postgresql`), at its default isolation (READ COMMITTED); pooled
connections are pinged before use, so a restarted server costs no request.
"""

import contextlib
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any, Final

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, create_engine, event, make_url
from sqlalchemy.engine import Connection
from sqlalchemy.exc import ArgumentError, NoSuchModuleError
from sqlalchemy.orm import Session, sessionmaker

from realim.leaderboard.config import SiteError

__all__ = [
    "BUSY_TIMEOUT_MS",
    "IMMEDIATE",
    "Database",
    "current_revision",
    "head_revision",
    "make_engine",
    "require_current",
    "upgrade",
]

BUSY_TIMEOUT_MS: Final = 30_000
IMMEDIATE: Final = "realim_immediate"  # execution option: begin SQLite transactions with BEGIN IMMEDIATE


def _sqlite_setup(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # let SQLAlchemy's "begin" hook below issue BEGIN itself
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: durable across application crashes
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get(IMMEDIATE) else "BEGIN")


def _shown(url: str) -> str:
    """A URL fit for a message: its password hidden."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return "(unparsable)"


def make_engine(url: str) -> Engine:
    """An engine for a database URL (`sqlite:///...` or `postgresql+psycopg://...`).

    Raises:
        SiteError: the URL cannot be parsed, or names a database or driver that is not installed.
    """
    try:
        engine = create_engine(url, pool_pre_ping=not url.startswith("sqlite"))
    except (ArgumentError, NoSuchModuleError, ImportError) as err:
        msg = (f"database URL {_shown(url)}: {err}; use sqlite:///FILE or "
               "postgresql+psycopg://USER:PASSWORD@HOST:PORT/NAME")  # fmt: skip
        raise SiteError(msg.replace("\n", " ")) from err
    if engine.dialect.name == "sqlite":
        _sqlite_setup(engine)
    return engine


class Database:
    """An engine and its two kinds of session: plain (reads, single writes) and write-locked (read, then write)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.engine = make_engine(url)
        self._plain = sessionmaker(self.engine, expire_on_commit=False)
        self._locked = sessionmaker(self.engine.execution_options(**{IMMEDIATE: True}), expire_on_commit=False)

    @contextlib.contextmanager
    def session(self) -> Iterator[Session]:
        """A session whose transaction commits when the block ends (rolled back on an exception)."""
        with self._plain.begin() as session:
            yield session

    @contextlib.contextmanager
    def write_session(self) -> Iterator[Session]:
        """A session holding the write lock from its first statement (SQLite: BEGIN IMMEDIATE)."""
        with self._locked.begin() as session:
            yield session

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()


def _alembic_config(connection: Connection) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(resources.files("realim.leaderboard").joinpath("migrations")))
    cfg.attributes["connection"] = connection
    return cfg


def upgrade(db: Database) -> str:
    """Migrate the database to the newest schema; returns the revision it is at."""
    with db.engine.begin() as conn:
        command.upgrade(_alembic_config(conn), "head")
    return current_revision(db)


def current_revision(db: Database) -> str:
    """The schema revision the database is at ("" before any migration)."""
    with db.engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision() or ""


def head_revision() -> str:
    """The newest schema revision this version of realim knows."""
    path = Path(str(resources.files("realim.leaderboard").joinpath("migrations")))
    cfg = Config()
    cfg.set_main_option("script_location", str(path))
    head = ScriptDirectory.from_config(cfg).get_current_head()
    return head or ""


def require_current(db: Database) -> None:
    """Refuse to serve or score from a database whose schema is older than this realim.

    Raises:
        SiteError: the database needs `realim leaderboard upgrade`.
    """
    have, want = current_revision(db), head_revision()
    if have != want:
        msg = f"database schema is at '{have or 'none'}', this realim needs '{want}'; run realim leaderboard upgrade"
        raise SiteError(msg)
