"""Site folders, their configuration and their migrations."""

import os
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from click.testing import CliRunner
from live_site import Live
from sqlalchemy import func, select

from realim.cli import cli
from realim.errors import OutputExistsError
from realim.leaderboard.auth import AuthError, create_token, verify_token
from realim.leaderboard.config import PhaseConfig, SiteError, load_site_config, site_config
from realim.leaderboard.db import Database, current_revision, head_revision, upgrade
from realim.leaderboard.models import Base, Scope, Team, Worker
from realim.leaderboard.site import init_site, open_site, upgrade_site


def test_the_migrations_create_exactly_the_models_tables(database_url: str) -> None:
    db = Database(database_url)
    assert current_revision(db) == ""
    assert upgrade(db) == head_revision() != ""
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    assert upgrade(db) == head_revision()  # again: nothing to do
    db.dispose()


def test_the_live_site_and_its_worker_run_on_the_backend(live: Live, backend: str) -> None:
    db = live.site.database()
    try:
        assert db.engine.dialect.name == backend
        with db.session() as session:  # the worker process registered itself in this database
            assert session.scalar(select(func.count()).select_from(Worker)) >= 1
    finally:
        db.dispose()
    assert (live.site.root / "realim.db").exists() == (backend == "sqlite")


@pytest.mark.parametrize("url", ["mysql+nothing://u:pw@host/db", "not a url"])
def test_a_bad_database_url_is_one_line_without_its_password(url: str) -> None:
    with pytest.raises(SiteError, match=r"^database URL .*; use sqlite:///FILE or postgresql\+psycopg://") as err:
        Database(url)
    assert "pw" not in str(err.value)


def test_a_site_is_made_once_and_its_secret_is_private(sim_dataset: Path, tmp_path: Path) -> None:
    site = init_site(tmp_path / "site", site_config(sim_dataset))
    assert [p.name for p in site.config.phases] == ["test"]
    assert (site.root / "secret.key").stat().st_mode & 0o077 == 0
    assert {p.name for p in site.root.iterdir()} >= {"site.yaml", "realim.db", "store", "inputs", "logs"}
    assert open_site(site.root).config == site.config  # site.yaml round-trips
    with pytest.raises(OutputExistsError, match="exists already, not overwriting"):
        init_site(tmp_path / "site", site_config(sim_dataset))
    assert upgrade_site(site.root) == head_revision()


def test_a_site_refuses_to_run_on_an_old_schema(sim_dataset: Path, tmp_path: Path) -> None:
    site = init_site(tmp_path / "site", site_config(sim_dataset))
    (site.root / "realim.db").unlink()
    with pytest.raises(SiteError, match=r"run realim leaderboard upgrade$"):
        open_site(site.root)
    res = CliRunner().invoke(cli, ["leaderboard", "upgrade", str(site.root)])
    assert res.exit_code == 0 and head_revision() in res.output
    open_site(site.root)


def test_not_a_site_is_one_line(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["leaderboard", "worker", str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.strip().endswith("not a realim site (no site.yaml or secret.key); make one with realim "
                                       "leaderboard init")  # fmt: skip


@pytest.mark.parametrize(
    ("yaml_text", "message"),
    [
        ("phases: [{name: t, splitt: default}]", r"phases\[0\]: unknown key 'splitt'"),
        ("phases: [{name: t, opens: yesterday}]", r"phases\[0\].opens: 'yesterday' is not an ISO 8601 date"),
        ("phases: [{name: t, limits: {per_day: 0}}]", r"phases\[0\].limits: every limit must be at least 1"),
        ("phases: [{name: 't/x'}]", r"phases\[0\].name: 't/x' must be letters, digits"),
        ("phases: [{name: t, private_share: 1.5}]", r"private_share: 1.5 must be in \[0, 1\)"),
        ("phases: [{name: t, opens: 2027-02-01, closes: 2027-01-01}]", r"closes .* must come after opens"),
        ("phases: [{name: a}, {name: a}]", r"phase names must be unique"),
        ("phases: [{name: t, public: maybe}]", r"phases\[0\].public: expected bool, got 'maybe'"),
        ("[1, 2", r"cannot be read as YAML"),
    ],
)
def test_a_bad_site_yaml_is_one_line_naming_the_key(tmp_path: Path, yaml_text: str, message: str) -> None:
    path = tmp_path / "site.yaml"
    path.write_text(f"dataset: {tmp_path}\n{yaml_text}\n" if not yaml_text.startswith("[") else yaml_text)
    with pytest.raises(SiteError, match=message) as err:
        load_site_config(path)
    assert "\n" not in str(err.value)


def test_init_refuses_a_phase_that_cannot_be_scored_and_leaves_nothing(sim_dataset: Path, tmp_path: Path) -> None:
    (tmp_path / "site.yaml").write_text("phases: [{name: t, split: nosuch}]\n")
    res = CliRunner().invoke(cli, ["leaderboard", "init", str(tmp_path / "site"), "--dataset", str(sim_dataset),
                                   "--config", str(tmp_path / "site.yaml"), "--no-seed"])  # fmt: skip
    assert res.exit_code == 2 and "phase 't':" in res.output and "no split 'nosuch'" in res.output
    assert not (tmp_path / "site").exists()


def test_a_phase_that_would_serve_a_hidden_phases_futures_is_refused(sim_dataset: Path, tmp_path: Path) -> None:
    phases = (PhaseConfig(name="hidden"), PhaseConfig(name="all", hidden=False))
    with pytest.raises(SiteError, match=r"^phase 'all' is not hidden, so it serves every window of sequence '.*', "
                                        r"whose futures the hidden phase 'hidden' scores"):  # fmt: skip
        init_site(tmp_path / "site", site_config(sim_dataset, phases=phases))
    assert not (tmp_path / "site").exists()


def test_tokens_are_stored_as_keyed_hashes_and_checked(tmp_path: Path) -> None:
    db = Database(f"sqlite:///{tmp_path / 't.db'}")
    upgrade(db)
    key = os.urandom(32)
    with db.session() as session:
        team = Team(name="a", hosted=False)
        session.add(team)
        session.flush()
        token = create_token(session, key, team, Scope.PARTICIPANT)
    raw = (tmp_path / "t.db").read_bytes()
    secret = token.split("_", 2)[2]  # the secret may itself hold "_" (url-safe base64)
    assert len(secret) >= 40 and secret.encode() not in raw  # only the hash is stored
    with db.session() as session:
        assert verify_token(session, key, token).team == "a"
        with pytest.raises(AuthError, match=r"^invalid token"):
            verify_token(session, os.urandom(32), token)  # another site's key
        with pytest.raises(AuthError, match=r"^invalid token"):
            verify_token(session, key, token[:-1] + ("A" if token[-1] != "A" else "B"))
    db.dispose()
