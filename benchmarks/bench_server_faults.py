"""The benchmark server under faults: the time from a worker's death to its job being scored by another (the lease
plus one claim), and what scoring in a child process under a time limit costs per job.

Run: .venv/bin/python -m benchmarks.bench_server_faults [--dataset D] [--lease 5] [--kills 5] [--jobs 10]

Simulates the default dataset (5 buildings x 2 sequences x 4 minutes, seed 0) unless --dataset names one, and makes
a site (SQLite) whose phase `bench` scores every window of the default split's test set (2,342 windows) with public
and private halves, without the follow-ahead board.
- death -> scored: two workers (`realim leaderboard worker --poll 0.2`) run; a file is submitted; when its row is
  `running`, the worker holding the lease is SIGKILLed mid-score, and the clock runs until the other worker has
  written the result (the database polled every 20 ms). A new worker replaces the dead one before the next kill.
  Expected: between 2/3 and 1 lease (the lease is extended every lease/3 s), plus one poll and one score.
- time-limit cost: the same file scored `--jobs` times in this process (`Scorer.score`, as the worker did before)
  and through `ScoringProcess.score` (the sha256 check of the stored file, the pipe both ways, the result
  unpickled); the median of each. Also the start of the first scoring process (its fork server importing the
  scoring code) and of a replacement after a kill (a fork of the fork server), each a median of three.
"""

import argparse
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from sqlalchemy import func, select

from realim.benchmark.prediction import Prediction, write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.leaderboard.admin import add_team, cancel_submission, phase_by_name
from realim.leaderboard.config import Limits, PhaseConfig, site_config
from realim.leaderboard.db import Database
from realim.leaderboard.intake import accept
from realim.leaderboard.models import Phase, State, Submission, Worker
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.site import Site, init_site
from realim.leaderboard.store import Store
from realim.leaderboard.worker import Outcome, ScoringProcess
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical

BIG = Limits(per_day=100_000, total=100_000, in_flight=100_000)


def _variant(pred: Prediction, out: Path, k: int) -> Path:
    """The prediction with another description: the same forecast, other bytes (a submission of its own)."""
    path = out / f"cv-{k}.npz"
    write_prediction(path, replace(pred, metadata={**pred.metadata, "description": f"variant {k}"}))
    return path


def _worker(site: Site) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "realim", "leaderboard", "worker", str(site.root), "--poll", "0.2"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _submit(site: Site, phase: Phase, team_id: int, path: Path) -> int:
    store = Store(site.store_dir)
    db = site.database()
    try:
        phase_set = Scorer(site.config.dataset, site.secret).phase_set(phase)
        with store.receive_file(path) as incoming:
            return accept(db, store, phase, phase_set, team_id, incoming).submission_id
    finally:
        db.dispose()


def _wait_workers(db: Database, count: int) -> None:
    """Wait until `count` workers have registered (each then polls the queue at once)."""
    while True:
        with db.session() as session:
            if session.scalar(select(func.count()).select_from(Worker)) == count:
                return
        time.sleep(0.05)


def _kill_to_scored(site: Site, phase: Phase, team_id: int, files: list[Path]) -> list[float]:
    """Seconds from the SIGKILL of the worker scoring each file to the result written by the other worker."""
    workers = {p.pid: p for p in (_worker(site), _worker(site))}
    db = site.database()
    times = []
    try:
        _wait_workers(db, 2)
        for path in files:
            sid = _submit(site, phase, team_id, path)
            while True:
                with db.session() as session:
                    sub = session.get_one(Submission, sid)
                if sub.state == State.RUNNING.value and sub.lease_owner:
                    break
                time.sleep(0.005)
            victim = workers.pop(int(sub.lease_owner.split(":")[1]))
            victim.send_signal(signal.SIGKILL)
            t0 = time.perf_counter()
            victim.wait()
            while True:
                with db.session() as session:
                    state = session.get_one(Submission, sid).state
                if state not in (State.RUNNING.value, State.QUEUED.value):
                    break
                time.sleep(0.02)
            times.append(time.perf_counter() - t0)
            assert state == State.SCORED.value, state
            fresh = _worker(site)
            workers[fresh.pid] = fresh
            _wait_workers(db, 2 + len(times))  # the dead workers' rows stay: they could not remove them
    finally:
        for proc in workers.values():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        db.dispose()
    return times


def _overhead(site: Site, phase: Phase, stored: Path, jobs: int) -> dict[str, float]:
    scorer = Scorer(site.config.dataset, site.secret)
    scorer.phase_set(phase)
    inproc = []
    for _ in range(jobs):
        t0 = time.perf_counter()
        scorer.score(stored, phase)
        inproc.append(time.perf_counter() - t0)
    scoring = ScoringProcess(site.config.dataset, site.secret, site.store_dir)
    t0 = time.perf_counter()
    reply = scoring.score(stored.stem, phase, timeout_s=600)
    first = time.perf_counter() - t0
    assert reply.outcome is Outcome.SCORED, reply.message
    child = []
    for _ in range(jobs):
        t0 = time.perf_counter()
        reply = scoring.score(stored.stem, phase, timeout_s=600)
        child.append(time.perf_counter() - t0)
        assert reply.outcome is Outcome.SCORED, reply.message
    restart = []
    for _ in range(3):
        scoring.close()  # as after a kill: the next job starts a new child from the fork server
        t0 = time.perf_counter()
        scoring.score(stored.stem, phase, timeout_s=600)
        restart.append(time.perf_counter() - t0 - statistics.median(child))
    scoring.close()
    return {"in-process score": statistics.median(inproc), "child score": statistics.median(child),
            "first child + truth + score": first, "replacement child + truth": statistics.median(restart)}  # fmt: skip


def main() -> None:
    """Build the site, measure, print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", type=Path, help="a dataset folder (default: simulate the default dataset)")
    ap.add_argument("--lease", type=float, default=5.0, help="the site's lease_s")
    ap.add_argument("--kills", type=int, default=5, help="workers killed mid-score")
    ap.add_argument("--jobs", type=int, default=10, help="scores timed for the time-limit cost")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        root = Path(tmp)
        dataset = args.dataset or synth_canonical(root / "sim-im", SynthConfig(), progress=False)
        phases = (PhaseConfig(name="bench", split="default", set_name="test", hidden=False, private_share=0.5,
                              followahead=False, limits=BIG),)  # fmt: skip
        site = init_site(root / "site", site_config(dataset, phases=phases, lease_s=args.lease))
        db = site.database()
        team = add_team(db, "bench")
        with db.session() as session:
            phase = phase_by_name(session, "bench")
        db.dispose()
        pred = predict_baseline("cv", open_dataset(dataset), "default", "test", load_protocol("realim-v1"))
        files = [_variant(pred, root, k) for k in range(args.kills + 1)]
        sid = _submit(site, phase, team.id, files[-1])
        db = site.database()
        with db.session() as session:
            stored = Store(site.store_dir).path_of(session.get_one(Submission, sid).sha256)
        cancel_submission(db, sid)  # stored for the cost figures; never in the workers' queue
        db.dispose()
        print(f"{pred.window_ids.size} windows per file, {stored.stat().st_size / 2**20:.1f} MiB")
        for name, seconds in _overhead(site, phase, stored, args.jobs).items():
            print(f"{name}: median {1000 * seconds:.0f} ms")
        times = _kill_to_scored(site, phase, team.id, files[:-1])
        print(f"death -> scored by another worker, lease {args.lease:g} s, {len(times)} kills: median "
              f"{statistics.median(times):.2f} s (min {min(times):.2f}, max {max(times):.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
