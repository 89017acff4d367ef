"""The live benchmark site of the server tests: a real database (SQLite in WAL mode or PostgreSQL), a real uvicorn
server on a free local port (in a thread), a real worker process, and prediction files made by the project's baselines.

Phases of the site, on a split of the small simulated dataset whose test set holds two sequences and whose val
set one (a phase that is not hidden serves every window, so it may not share a sequence with a hidden one):
- `test`: hidden (the protocol's hidden rule) on the test set, public and private halves;
- `closed`: the same, closed in the past (its private half is public now);
- `open`: every window of the val set (not hidden), no private half, small limits and a 1 MiB upload cap; no
  follow-ahead board (most tests submit here; the board's own tests use `one`, the same set);
- `one`: every window of the val set, one submission per team in all.
"""

import datetime as dt
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import uvicorn

from realim.benchmark.hidden import restrict_prediction
from realim.benchmark.prediction import read_prediction, write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.io import save_json
from realim.leaderboard.admin import add_team, add_token, phase_by_name
from realim.leaderboard.config import Limits, PhaseConfig, site_config
from realim.leaderboard.models import Scope
from realim.leaderboard.phaseset import PhaseSet
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.seed import seed_site
from realim.leaderboard.server import bind, create_app, log_config
from realim.leaderboard.site import Site, init_site
from realim.leaderboard.store import Store
from realim.leaderboard.worker import wait_for_queue
from realim.models.baselines import predict_baseline

PAST = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)


@dataclass
class Live:
    """The running site and what the tests talk to it with."""

    site: Site
    url: str
    dataset: Path
    split: str
    admin: str
    team_a: str
    team_b: str
    files: Path
    worker_log: Path
    app: Any = None

    def client(self, token: str | None = None) -> httpx.Client:
        """An HTTP client of the live server."""
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60.0)

    def store(self) -> Store:
        """The site's upload store."""
        return Store(self.site.store_dir)

    def wait_idle(self, timeout_s: float = 60.0) -> None:
        """Wait until the worker has emptied the queue."""
        db = self.site.database()
        try:
            assert wait_for_queue(db, timeout_s=timeout_s), "the queue did not drain"
        finally:
            db.dispose()

    def phase_set(self, name: str) -> PhaseSet:
        """A phase's scored set, as the server loads it."""
        db = self.site.database()
        try:
            with db.session() as session:
                phase = phase_by_name(session, name)
        finally:
            db.dispose()
        return Scorer(self.site.config.dataset, self.site.secret).phase_set(phase)

    def variant(self, method: str, tag: str) -> Path:
        """The `open` phase's prediction of a baseline with `tag` in its description: other bytes, same forecast."""
        path = self.files / f"{method}-{tag}.npz"
        if not path.exists():
            pred = read_prediction(self.prediction(method), protocol=load_protocol("realim-v1"),
                                   expected_ids=self.phase_set("open").window_ids)  # fmt: skip
            write_prediction(path, replace(pred, metadata={**pred.metadata, "description": tag}))
        return path

    def path_only(self, method: str) -> Path:
        """The `open` phase's prediction of a baseline with every non-root joint NaN (a path-only file)."""
        path = self.files / f"{method}-path-only.npz"
        if not path.exists():
            pred = read_prediction(self.prediction(method), protocol=load_protocol("realim-v1"),
                                   expected_ids=self.phase_set("open").window_ids)  # fmt: skip
            joints = np.full_like(pred.joints, np.nan)
            joints[:, :, ROOT] = pred.joints[:, :, ROOT]
            meta = {**pred.metadata, "method": f"{method} path-only"}
            write_prediction(path, replace(pred, joints=joints, metadata=meta))
        return path

    def prediction(self, method: str, phase: str = "open", *, protocol: str = "realim-v1",
                   split: str | None = None) -> Path:  # fmt: skip
        """A baseline's prediction file for a phase (cached by its arguments)."""
        name = f"{method}-{phase}-{protocol}-{'same' if split is None else Path(split).stem}.npz"
        path = self.files / name
        if not path.exists():
            ds = open_dataset(self.dataset)
            set_name = "test" if phase in ("test", "closed") else "val"
            pred = predict_baseline(method, ds, split or self.split, set_name, load_protocol(protocol))
            if phase in ("test", "closed"):  # a hidden phase scores a subset of the set's windows
                pred = restrict_prediction(pred, self.phase_set(phase).window_ids)
            write_prediction(path, pred)
        return path


def _split_file(dataset: Path, out: Path) -> Path:
    ids = open_dataset(dataset).sequence_ids
    save_json(out, {"format": "realim-split", "format_version": 1, "name": "lb", "description": "two test sequences",
                    "sets": {"train": [ids[2]], "val": [ids[1]], "test": [ids[0], ids[3]]}})  # fmt: skip
    return out


class _Thread(threading.Thread):
    def __init__(self, server: uvicorn.Server, sock: Any) -> None:
        super().__init__(daemon=True)
        self.server, self.sock = server, sock

    def run(self) -> None:
        self.server.run(sockets=[self.sock])


def start_live(sim_dataset: Path, root: Path, database: str | None = None) -> Iterator[Live]:
    """Make the site in `root` (on `database`, an SQLAlchemy URL; None: its SQLite file), serve it, start its
    worker; yield it, then stop both."""
    split = str(_split_file(sim_dataset, root / "lb-split.json"))
    phases = (
        PhaseConfig(name="open", split=split, set_name="val", hidden=False, private_share=0.0, max_upload_mb=1,
                    limits=Limits(per_day=4, total=6, in_flight=3), followahead=False),
        PhaseConfig(name="test", split=split, hidden=True, private_share=0.5),
        PhaseConfig(name="closed", split=split, hidden=True, private_share=0.5, opens=PAST,
                    closes=PAST + dt.timedelta(days=1)),
        PhaseConfig(name="one", split=split, set_name="val", hidden=False, private_share=0.0,
                    limits=Limits(per_day=1, total=1)),
    )  # fmt: skip
    site = init_site(
        root / "site", site_config(sim_dataset, title="Test bench", phases=phases, lease_s=5.0, database=database)
    )
    seed_site(site, reference=True, echo=lambda _line: None)
    db = site.database()
    add_team(db, "hosts")
    tokens = [add_token(db, site.secret, "hosts", Scope.ADMIN)]
    for name in ("team A", "team B"):
        add_team(db, name)
        tokens.append(add_token(db, site.secret, name, Scope.PARTICIPANT))
    db.dispose()
    worker_log = site.logs_dir / "worker-test.log"
    with worker_log.open("wb") as out:
        worker = subprocess.Popen([sys.executable, "-m", "realim", "leaderboard", "worker", str(site.root), "--poll",
                                   "0.05"], stdout=out, stderr=subprocess.STDOUT)  # fmt: skip
    sock = bind("127.0.0.1", 0)
    server = uvicorn.Server(uvicorn.Config(create_app(site), log_config=log_config(site, console=False)))
    thread = _Thread(server, sock)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        files = root / "files"
        files.mkdir()
        lv = Live(site=site, url=f"http://127.0.0.1:{sock.getsockname()[1]}", dataset=sim_dataset, split=split,
                  admin=tokens[0], team_a=tokens[1], team_b=tokens[2], files=files, worker_log=worker_log,
                  app=server.config.app)  # fmt: skip
        lv.wait_idle(300)  # seeding scores 16 files, each on the follow-ahead task too
        yield lv
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        worker.terminate()
        worker.wait(timeout=20)
        sock.close()
