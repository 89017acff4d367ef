"""The host's commands: `realim leaderboard admin ...` on a site folder, and `serve` stopping with its workers."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from click.testing import CliRunner
from sqlalchemy import select

from realim.cli import cli
from realim.leaderboard.config import site_config
from realim.leaderboard.models import Worker
from realim.leaderboard.site import Site, init_site


@pytest.fixture
def site(sim_dataset: Path, tmp_path: Path) -> Site:
    return init_site(tmp_path / "site", site_config(sim_dataset))


def _run(*args: str) -> str:
    res = CliRunner().invoke(cli, ["leaderboard", *args])
    assert res.exit_code == 0, res.output
    return res.output


def test_admin_commands_manage_teams_tokens_and_phases(site: Site) -> None:
    root = str(site.root)
    assert "added team 'Lab A'" in _run("admin", root, "add-team", "Lab A")
    token = _run("admin", root, "add-token", "Lab A", "--label", "first").strip()
    assert token.startswith("rlm_")
    listed = _run("admin", root, "tokens")
    token_id = token.split("_")[1]
    assert token_id in listed and "active" in listed and token.split("_", 2)[2] not in listed
    assert f"revoked token {token_id}" in _run("admin", root, "revoke", token_id)
    assert "revoked" in _run("admin", root, "tokens")
    assert "closes" in _run("admin", root, "close", "test", "--at", "2030-01-01T00:00:00")
    assert "no close date" in _run("admin", root, "open", "test")
    again = CliRunner().invoke(cli, ["leaderboard", "admin", root, "add-team", "Lab A"])
    assert again.exit_code == 2 and "team 'Lab A' exists already" in again.output
    missing = CliRunner().invoke(cli, ["leaderboard", "admin", root, "add-token", "Lab Z"])
    assert missing.exit_code == 2 and "no team 'Lab Z'" in missing.output
    bad = CliRunner().invoke(cli, ["leaderboard", "admin", root, "cancel", "99"])
    assert bad.exit_code == 2 and "no submission 99" in bad.output
    wrong = CliRunner().invoke(cli, ["leaderboard", "admin", root, "rescore", "--phase", "nope"])
    assert wrong.exit_code == 2 and "no phase 'nope' (phases: test)" in wrong.output
    assert '"queue"' in _run("admin", root, "status")


def test_serve_stops_its_workers_when_it_is_stopped(site: Site) -> None:
    cmd = [sys.executable, "-m", "realim", "leaderboard", "serve", str(site.root), "--port", "0", "--poll", "0.1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        url = line.split(" at ", 1)[1].split("/ with", 1)[0]
        db = site.database()
        deadline = time.monotonic() + 60
        pids: list[int] = []
        while not pids and time.monotonic() < deadline:
            with db.session() as session:
                pids = list(session.scalars(select(Worker.pid)))
            time.sleep(0.1)
        db.dispose()
        assert pids, "the worker never reported"
        assert httpx.get(f"{url}/api/v1/status", timeout=10).json()["queue"]["workers_alive"] == 1
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        if proc.stdout is not None:
            proc.stdout.close()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and _alive(pids[0]):
        time.sleep(0.1)
    assert not _alive(pids[0]), "the worker outlived its server"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its parent) is gone for our purpose
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"
