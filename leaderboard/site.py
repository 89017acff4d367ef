"""A site folder: configuration, database, upload store, served inputs, logs and the site's secret key.

```
SITE/
  site.yaml         the configuration it was made with (realim.leaderboard.config)
  realim.db         SQLite database in WAL mode (unless site.yaml names another database)
  secret.key        32 random bytes, mode 0600: keys the token hashes, session cookies and the halves
  store/            uploads, content-addressed by sha256, read-only (realim.leaderboard.store)
  inputs/           each phase's served inputs (histories, local maps; never futures)
  logs/             server and worker logs (tokens never appear in them)
```
"""

import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import yaml
from sqlalchemy import select

from realim.io import atomic_dir, refuse_existing
from realim.leaderboard.config import SiteConfig, SiteError, config_to_dict, load_site_config
from realim.leaderboard.db import Database, require_current, upgrade
from realim.leaderboard.models import Phase
from realim.leaderboard.phaseset import check_phases

__all__ = ["CONFIG_FILE", "DB_FILE", "SECRET_FILE", "Site", "init_site", "open_site", "upgrade_site"]

CONFIG_FILE: Final = "site.yaml"
DB_FILE: Final = "realim.db"
SECRET_FILE: Final = "secret.key"


@dataclass(frozen=True)
class Site:
    """An open site: its folder, configuration and secret key.

    Attributes:
        root: the site folder.
        config: its configuration.
        secret: the site's 32-byte secret key.
    """

    root: Path
    config: SiteConfig
    secret: bytes

    @property
    def store_dir(self) -> Path:
        """The upload store."""
        return self.root / "store"

    @property
    def inputs_dir(self) -> Path:
        """Each phase's served inputs."""
        return self.root / "inputs"

    @property
    def logs_dir(self) -> Path:
        """Logs of the server and the workers."""
        return self.root / "logs"

    @property
    def database_url(self) -> str:
        """The database: $REALIM_DATABASE_URL, else site.yaml's `database`, else the site's SQLite file."""
        return os.environ.get("REALIM_DATABASE_URL") or self.config.database or f"sqlite:///{self.root / DB_FILE}"

    def database(self) -> Database:
        """A new connection pool to the site's database."""
        return Database(self.database_url)


def _write_phases(db: Database, config: SiteConfig) -> None:
    with db.write_session() as session:
        known = set(session.scalars(select(Phase.name)))
        for p in config.phases:
            if p.name in known:
                continue
            session.add(Phase(
                name=p.name, split=p.split, set_name=p.set_name, protocol=p.protocol, opens_at=p.opens,
                closes_at=p.closes, public=p.public, hidden=p.hidden, private_share=p.private_share,
                per_day=p.limits.per_day, total=p.limits.total, in_flight=p.limits.in_flight,
                count_failed=p.limits.count_failed, max_upload_mb=p.max_upload_mb, followahead=p.followahead,
            ))  # fmt: skip


def init_site(root: Path, config: SiteConfig) -> Site:
    """Make a new site folder (built aside, renamed into place) with its database migrated and phases written.

    Raises:
        OutputExistsError: `root` exists already.
        SiteError: a phase cannot be scored, or would give a hidden phase's futures away (nothing is written).
    """
    root = Path(root).resolve()
    refuse_existing(root)
    check_phases(config)
    with atomic_dir(root) as tmp:
        for sub in ("store", "inputs", "logs"):
            (tmp / sub).mkdir()
        (tmp / CONFIG_FILE).write_text(yaml.safe_dump(config_to_dict(config), sort_keys=False), encoding="utf-8")
        key = tmp / SECRET_FILE
        key.touch(mode=0o600)
        key.write_bytes(secrets.token_bytes(32))
    site = open_site(root, check_schema=False)
    db = site.database()
    try:
        upgrade(db)
        _write_phases(db, config)
    finally:
        db.dispose()
    return site


def open_site(root: Path, *, check_schema: bool = True) -> Site:
    """Open an existing site folder.

    Args:
        root: the site folder.
        check_schema: refuse a database whose schema is older than this realim (see `upgrade_site`).

    Raises:
        SiteError: not a site folder, or its database needs an upgrade.
    """
    root = Path(root).resolve()
    if not (root / CONFIG_FILE).is_file() or not (root / SECRET_FILE).is_file():
        msg = f"{root}: not a realim site (no {CONFIG_FILE} or {SECRET_FILE}); make one with realim leaderboard init"
        raise SiteError(msg)
    secret = (root / SECRET_FILE).read_bytes()
    if len(secret) != 32:
        msg = f"{root / SECRET_FILE}: must hold 32 bytes, holds {len(secret)}; the site's key is damaged"
        raise SiteError(msg)
    site = Site(root=root, config=load_site_config(root / CONFIG_FILE), secret=secret)
    if check_schema:
        db = site.database()
        try:
            require_current(db)
        finally:
            db.dispose()
    return site


def upgrade_site(root: Path) -> str:
    """Migrate a site's database to this realim's schema; returns the revision."""
    site = open_site(root, check_schema=False)
    db = site.database()
    try:
        return upgrade(db)
    finally:
        db.dispose()
