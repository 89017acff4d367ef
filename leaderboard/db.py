"""Connections to the site's database and its migrations (Alembic, from the first version).

SQLite runs in WAL mode (readers never wait for the one writer) with a busy timeout. A write transaction that
first reads and then decides (a quota check, then an insert) must hold the write lock from its start, or two
of them could both pass the check: `write_session` opens it with `BEGIN IMMEDIATE` on SQLite; on PostgreSQL the
same code locks the rows it reads (`SELECT ... FOR UPDATE`, a no-op in SQLite's compiler). Every write goes
through `write_session` (where the lock waits below live); a plain `session` only reads.

"database is locked": SQLite's busy handler waits up to `busy_timeout_ms` for the write lock; when another writer
holds it longer (a long `VACUUM`, a host's `sqlite3` shell in a transaction), `BEGIN IMMEDIATE` is tried again
with exponential back-off and jitter until `lock_wait_s` have passed, then `DatabaseBusyError` is raised, which the
web process answers with 503 and `Retry-After` (never a 500) and a worker waits out.

PostgreSQL is reached through psycopg 3 (`postgresql+psycopg://USER:PASSWORD@HOST:PORT/NAME`, or a unix socket:
`postgresql+psycopg://USER@/NAME?host=/run/postgresql`), at its default isolation (READ COMMITTED); pooled
connections are pinged before use, so a restarted server costs no request.
"""

import contextlib
import itertools
import logging
import random
import sqlite3
import time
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
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from realim.leaderboard.config import SiteError

__all__ = [
    "BUSY_TIMEOUT_MS",
    "IMMEDIATE",
    "LOCK_WAIT_S",
    "Database",
    "DatabaseBusyError",
    "current_revision",
    "head_revision",
    "is_locked",
    "make_engine",
    "require_current",
    "upgrade",
]

BUSY_TIMEOUT_MS: Final = 5_000  # SQLite's own wait for a lock, per try
LOCK_WAIT_S: Final = 30.0  # the whole wait for the write lock, over every try, before DatabaseBusyError
IMMEDIATE: Final = "realim_immediate"  # execution option: begin SQLite transactions with BEGIN IMMEDIATE
_BACKOFF_S: Final = (0.05, 1.0)  # first and longest pause between tries (doubling, with jitter)
_log = logging.getLogger("realim.leaderboard")


class DatabaseBusyError(SiteError):
    """The database's write lock stayed held by another writer past the whole wait; retry later."""


def is_locked(err: BaseException) -> bool:
    """Whether an error is SQLite's "database is locked" (SQLITE_BUSY and its extended codes)."""
    orig = err.orig if isinstance(err, OperationalError) else err
    code = getattr(orig, "sqlite_errorcode", None)
    return isinstance(orig, sqlite3.OperationalError) and code is not None and code & 0xFF == sqlite3.SQLITE_BUSY


def _begin_immediate(conn: Connection, lock_wait_s: float) -> None:
    """BEGIN IMMEDIATE, tried again with back-off while another writer holds the lock, up to `lock_wait_s`.

    Raises:
        DatabaseBusyError: the lock was not free within `lock_wait_s`.
    """
    start = time.monotonic()
    pause_s = _BACKOFF_S[0]
    for attempt in itertools.count(1):
        try:
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        except OperationalError as err:
            waited_s = time.monotonic() - start
            if not is_locked(err):
                raise
            if waited_s >= lock_wait_s:
                msg = (f"the database stayed locked by another writer for {waited_s:.0f} s ({attempt} tries); "
                       "retry in a few seconds")  # fmt: skip
                raise DatabaseBusyError(msg) from err
            _log.warning("database is locked: write lock try %d failed after %.1f s; trying again", attempt, waited_s)
            time.sleep(min(pause_s * (0.5 + random.random()), max(lock_wait_s - waited_s, 0.0)))
            pause_s = min(2 * pause_s, _BACKOFF_S[1])
        else:
            return


def _sqlite_setup(engine: Engine, busy_timeout_ms: int, lock_wait_s: float) -> None:
    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # let SQLAlchemy's "begin" hook below issue BEGIN itself
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: durable across application crashes
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        if conn.get_execution_options().get(IMMEDIATE):
            _begin_immediate(conn, lock_wait_s)
        else:
            conn.exec_driver_sql("BEGIN")  # deferred: takes no lock until its first write


def _shown(url: str) -> str:
    """A URL fit for a message: its password hidden."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return "(unparsable)"


def make_engine(url: str, *, busy_timeout_ms: int = BUSY_TIMEOUT_MS, lock_wait_s: float = LOCK_WAIT_S) -> Engine:
    """An engine for a database URL (`sqlite:///...` or `postgresql+psycopg://...`).

    Args:
        url: the database.
        busy_timeout_ms: SQLite: how long one try waits for a lock.
        lock_wait_s: SQLite: how long a write transaction waits for the write lock over all its tries.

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
        _sqlite_setup(engine, busy_timeout_ms, lock_wait_s)
    return engine


class Database:
    """An engine and its two kinds of session: plain (reads, single writes) and write-locked (read, then write)."""

    def __init__(self, url: str, *, busy_timeout_ms: int = BUSY_TIMEOUT_MS, lock_wait_s: float = LOCK_WAIT_S) -> None:
        """Connect (lazily) to a database; the SQLite lock waits as in `make_engine`."""
        self.url = url
        self.engine = make_engine(url, busy_timeout_ms=busy_timeout_ms, lock_wait_s=lock_wait_s)
        self._plain = sessionmaker(self.engine, expire_on_commit=False)
        self._locked = sessionmaker(self.engine.execution_options(**{IMMEDIATE: True}), expire_on_commit=False)

    @contextlib.contextmanager
    def session(self) -> Iterator[Session]:
        """A session whose transaction commits when the block ends (rolled back on an exception)."""
        with self._plain.begin() as session:
            yield session

    @contextlib.contextmanager
    def write_session(self) -> Iterator[Session]:
        """A session holding the write lock from its first statement (SQLite: BEGIN IMMEDIATE, retried).

        Raises:
            DatabaseBusyError: SQLite: another writer held the lock for longer than the whole wait.
        """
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
