"""Fixtures of the server tests: the live site (live_site.py), made once per test session and per database.

Every test that takes `database_url` or `live` runs twice: on SQLite (a file in WAL mode) and on PostgreSQL (a
throw-away cluster that postgres.py starts once per session). Without PostgreSQL the second run is skipped with
the reason, except under CI (`CI=true`), where it fails: CI must run them.
"""

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from live_site import Live, start_live
from postgres import PostgresServer, PostgresUnavailable, start_postgres

BACKENDS = ("sqlite", "postgresql")


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """A PostgreSQL server for the whole session (skipped, or failed under CI, when it cannot start)."""
    try:
        server = start_postgres()
    except PostgresUnavailable as err:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI must run the PostgreSQL tests: {err}")
        pytest.skip(f"no PostgreSQL server: {err}")
    yield server
    server.stop()


@pytest.fixture(scope="session", params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    """The database the site runs on: "sqlite" or "postgresql"."""
    return str(request.param)


def _new_database(backend: str, request: pytest.FixtureRequest, folder: Path) -> str:
    """A new empty database of the backend: an SQLite file in `folder`, or a database of the session's server."""
    if backend == "postgresql":
        server: PostgresServer = request.getfixturevalue("postgres")
        return server.create_database()
    return f"sqlite:///{folder / f'{uuid.uuid4().hex[:8]}.db'}"


@pytest.fixture
def database_url(backend: str, request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """The URL of a new, empty (not migrated) database of the backend, for one test."""
    return _new_database(backend, request, tmp_path)


@pytest.fixture(scope="session")
def live(
    sim_dataset: Path, backend: str, request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Live]:
    """The live site on the backend (made once per session; tests use their own teams where they spend quota)."""
    root = tmp_path_factory.mktemp(f"lb-{backend}")
    database = None if backend == "sqlite" else _new_database(backend, request, root)
    yield from start_live(sim_dataset, root, database=database)
