"""A throw-away PostgreSQL server for the server tests: Debian's `postgresql` binaries (scripts/setup.sh installs
them), a cluster made with `initdb` in a temporary folder, started with `pg_ctl`, stopped and removed afterwards.

The server listens on a unix socket in its own folder only (`listen_addresses = ''`): nothing on the network
reaches it and no port can collide with another test run. PostgreSQL refuses to run as root, so when the tests
run as root (here and in CI) every server command runs as the unprivileged user `nobody` (`runuser -u nobody`),
which owns the folder; the tests, as root, still reach the socket. Durability is off (`fsync = off`): the
cluster lives for one test session.
"""

import contextlib
import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import psycopg

__all__ = ["PG_USER", "PostgresServer", "PostgresUnavailable", "start_postgres"]

PG_USER: Final = "nobody"  # the system user the server runs as when the tests run as root
SUPERUSER: Final = "realim"  # the cluster's superuser (trust authentication on its private socket)
PORT: Final = 5432  # names the socket file only: no TCP listener


class PostgresUnavailable(Exception):  # noqa: N818 (a condition the fixture turns into a skip or a failure)
    """No PostgreSQL server could be started here (binaries missing, or initdb / pg_ctl failed)."""


def _bin_dir() -> Path:
    """The newest installed PostgreSQL's bin folder (Debian keeps them in /usr/lib/postgresql/<major>/bin)."""
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"), key=lambda p: int(p.parent.parent.name))
    if found:
        return found[-1].parent
    on_path = shutil.which("initdb")
    if on_path:
        return Path(on_path).parent
    msg = "PostgreSQL is not installed (no initdb): run scripts/setup.sh (apt package postgresql)"
    raise PostgresUnavailable(msg)


@dataclass
class PostgresServer:
    """A running throw-away cluster.

    Attributes:
        root: its temporary folder (data/, the socket, server.log).
        bin_dir: the PostgreSQL binaries it runs.
        as_user: the command prefix that runs a server command as the unprivileged user ([] when not root).
    """

    root: Path
    bin_dir: Path
    as_user: list[str]

    @property
    def socket_dir(self) -> Path:
        """The folder holding the server's socket."""
        return self.root

    def url(self, database: str) -> str:
        """The SQLAlchemy URL of one database of this server (psycopg 3, over the private socket)."""
        return f"postgresql+psycopg://{SUPERUSER}@/{database}?host={self.socket_dir}&port={PORT}"

    def create_database(self) -> str:
        """A new empty database; returns its SQLAlchemy URL."""
        name = f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(host=str(self.socket_dir), port=PORT, user=SUPERUSER, dbname="postgres",
                             autocommit=True) as conn:  # fmt: skip
            conn.execute(f'CREATE DATABASE "{name}"')  # CREATE DATABASE cannot run in a transaction
        return self.url(name)

    def stop(self) -> None:
        """Stop the server (fast shutdown: it disconnects clients) and remove its folder."""
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            subprocess.run([*self.as_user, str(self.bin_dir / "pg_ctl"), "-D", str(self.root / "data"), "-m", "fast",
                            "-w", "stop"], cwd=self.root, capture_output=True, timeout=60, check=True)  # fmt: skip
        shutil.rmtree(self.root, ignore_errors=True)


def _run(cmd: list[str], cwd: Path, what: str) -> None:
    try:
        done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        msg = f"{what} failed: {err}"
        raise PostgresUnavailable(msg) from err
    if done.returncode != 0:
        msg = f"{what} failed ({done.returncode}): {(done.stderr or done.stdout).strip()[-600:]}"
        raise PostgresUnavailable(msg)


def start_postgres() -> PostgresServer:
    """Make a cluster in a new temporary folder and start it; the caller stops it (`PostgresServer.stop`).

    Raises:
        PostgresUnavailable: no binaries, or the cluster could not be made or started (the message says why).
    """
    bin_dir = _bin_dir()
    # Not under pytest's tmp_path: its parents are private to root and the server's user could not enter them.
    root = Path(tempfile.mkdtemp(prefix="realim-pg-"))
    as_user: list[str] = []
    if os.geteuid() == 0:
        entry = pwd.getpwnam(PG_USER)
        os.chown(root, entry.pw_uid, entry.pw_gid)
        as_user = ["runuser", "-u", PG_USER, "--"]
    server = PostgresServer(root=root, bin_dir=bin_dir, as_user=as_user)
    try:
        _run([*as_user, str(bin_dir / "initdb"), "-D", str(root / "data"), "-U", SUPERUSER, "--auth=trust",
              "-E", "UTF8", "--locale=C", "--no-sync"], root, "initdb")  # fmt: skip
        options = f"-c listen_addresses='' -k {root} -p {PORT} -c fsync=off -c full_page_writes=off"
        _run([*as_user, str(bin_dir / "pg_ctl"), "-D", str(root / "data"), "-l", str(root / "server.log"),
              "-o", options, "-w", "-t", "60", "start"], root, "pg_ctl start")  # fmt: skip
    except PostgresUnavailable as err:
        log = root / "server.log"
        tail = log.read_text(encoding="utf-8", errors="replace").strip()[-400:] if log.exists() else ""
        server.stop()
        raise PostgresUnavailable(f"{err} {tail}".strip()) from err
    return server
