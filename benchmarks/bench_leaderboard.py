"""The benchmark server's figures: upload -> scored (one worker, SQLite, a 2,342-window file; budget median 3 s),
a board while two workers score (budget p95 50 ms), a board of 10,000 submissions (budget 100 ms).

Run: .venv/bin/python -m benchmarks.bench_leaderboard [--dataset D] [--uploads 5] [--reads 200]

Simulates the default dataset (5 buildings x 2 sequences x 4 minutes, seed 0) unless --dataset names one, makes a
site whose phase `bench` scores every window of the default split's test set (2,342 windows) with public and
private halves, and serves it with `realim leaderboard serve` (one worker polling every 0.2 s) on a free port.
Times are measured by an httpx client on the same machine, so they include the loopback round trip:
- upload -> scored: from the start of the upload to the poll (every 50 ms) that sees `scored`;
- board under scoring: GET of the JSON board and the HTML page while two workers score 20 queued files;
- board of 10,000: 10,000 scored submissions (copies of a real result) inserted in the database, then GET.
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import httpx

from realim.benchmark.prediction import read_prediction, write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.leaderboard.admin import add_team, add_token
from realim.leaderboard.config import Limits, PhaseConfig, site_config
from realim.leaderboard.models import Result, Scope, State, Submission
from realim.leaderboard.site import Site, init_site
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical

BIG = Limits(per_day=100_000, total=100_000, in_flight=100_000)


def _variants(dataset: Path, out: Path, n: int) -> list[Path]:
    """n prediction files of the test set with the same forecast and different bytes (their descriptions)."""
    protocol = load_protocol("realim-v1")
    pred = predict_baseline("cv", open_dataset(dataset), "default", "test", protocol)
    files = []
    for k in range(n):
        path = out / f"cv-{k}.npz"
        write_prediction(path, replace(pred, metadata={**pred.metadata, "description": f"variant {k}"}))
        files.append(path)
    read_prediction(files[0], protocol=protocol, expected_ids=pred.window_ids)  # a valid file
    return files


def _serve(site: Site, workers: int) -> tuple[subprocess.Popen[str], str]:
    cmd = [sys.executable, "-m", "realim", "leaderboard", "serve", str(site.root), "--port", "0", "--workers",
           str(workers), "--poll", "0.2"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    url = line.split(" at ", 1)[1].split("/ with", 1)[0]
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/api/v1/status", timeout=2).status_code == 200:
                break
        except httpx.TransportError:
            time.sleep(0.1)
    return proc, url


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    proc.wait(timeout=60)
    if proc.stdout is not None:
        proc.stdout.close()


def _upload(client: httpx.Client, path: Path) -> int:
    r = client.post("/api/v1/phases/bench/submissions", content=path.read_bytes())
    r.raise_for_status()
    return int(r.json()["submission"])


def _end_to_end(client: httpx.Client, path: Path) -> float:
    t0 = time.perf_counter()
    sid = _upload(client, path)
    while client.get(f"/api/v1/submissions/{sid}").json()["state"] != State.SCORED.value:
        time.sleep(0.05)
    return time.perf_counter() - t0


def _get_times(client: httpx.Client, route: str, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        client.get(route).raise_for_status()
        out.append(time.perf_counter() - t0)
    return out


def _p95(times: list[float]) -> float:
    return sorted(times)[max(0, round(0.95 * len(times)) - 1)]


def _fill(site: Site, count: int) -> None:
    """Insert `count` scored submissions, each a copy of the newest real one and its result."""
    db = site.database()
    with db.write_session() as session:
        model = session.query(Submission).filter(Submission.result_id.is_not(None)).order_by(Submission.id.desc())
        sub = model.first()
        assert sub is not None and sub.result_id is not None
        res = session.get_one(Result, sub.result_id)
        for k in range(count):
            copy = Submission(phase_id=sub.phase_id, team_id=sub.team_id, kind=sub.kind, sha256=f"{k:064x}",
                              size_bytes=sub.size_bytes, method=f"filler {k}", file_metadata=sub.file_metadata,
                              state=State.SCORED.value, priority=1)  # fmt: skip
            session.add(copy)
            session.flush()
            r = Result(submission_id=copy.id, record=res.record, public=res.public, private=res.private,
                       summary=res.summary, protocol_sha256=res.protocol_sha256, scorer_version=res.scorer_version,
                       worker="bench")  # fmt: skip
            session.add(r)
            session.flush()
            copy.result_id = r.id
    db.dispose()


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="A dataset with a `default` split (default: simulate one).")
    parser.add_argument("--uploads", type=int, default=5)
    parser.add_argument("--reads", type=int, default=200)
    parser.add_argument("--rows", type=int, default=10_000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        dataset = args.dataset or synth_canonical(root / "sim-im", SynthConfig(), progress=False)
        phase = PhaseConfig(name="bench", hidden=False, private_share=0.5, limits=BIG)
        site = init_site(root / "site", site_config(dataset, phases=(phase,)))
        db = site.database()
        add_team(db, "bench")
        token = add_token(db, site.secret, "bench", Scope.PARTICIPANT)
        db.dispose()
        files = _variants(dataset, root, args.uploads + 21)
        proc, url = _serve(site, workers=1)
        try:
            with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=120) as client:
                _end_to_end(client, files[-1])  # warm-up: the worker loads the phase's truth once
                e2e = [_end_to_end(client, f) for f in files[: args.uploads]]
                windows = client.get("/api/v1/phases/bench").json()
                idle = _get_times(client, "/api/v1/phases/bench/board", args.reads)
                worker = [sys.executable, "-m", "realim", "leaderboard", "worker", str(site.root), "--poll", "0.2"]
                extra = subprocess.Popen(worker, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                time.sleep(3.0)  # the second worker starts and loads the truth
                queued = [_upload(client, f) for f in files[args.uploads : args.uploads + 20]]
                busy = client.get("/api/v1/status").json()["queue"]
                json_board = _get_times(client, "/api/v1/phases/bench/board", args.reads)
                html_board = _get_times(client, "/phases/bench", args.reads // 2)
                after = client.get("/api/v1/status").json()["queue"]
                while client.get(f"/api/v1/submissions/{queued[-1]}").json()["state"] != "scored":
                    time.sleep(0.2)
                extra.terminate()
                extra.wait(timeout=60)
                _fill(site, args.rows)
                first_html = _get_times(client, "/phases/bench", 1)[0]  # rebuilds the board (its rows changed)
                rows = len(client.get("/api/v1/phases/bench/board").json()["rows"])
                big_json = _get_times(client, "/api/v1/phases/bench/board", 10)
                big_html = _get_times(client, "/phases/bench", 10)
        finally:
            _stop(proc)
    print(f"phase 'bench': {windows['name']}, every window of default/test, halves; "
          f"{len(files)} files of 2,342 windows expected")  # fmt: skip
    print(f"upload -> scored, one worker, SQLite: median {statistics.median(e2e):.2f} s "
          f"(min {min(e2e):.2f}, max {max(e2e):.2f}, {len(e2e)} uploads)   (budget median 3 s)")  # fmt: skip
    print(f"board of {len(e2e) + 1} submissions, no scoring: JSON p50 {statistics.median(idle) * 1e3:.1f} ms, "
          f"p95 {_p95(idle) * 1e3:.1f} ms ({len(idle)} GETs)")  # fmt: skip
    print(f"board while two workers score (queue {busy['queued']} queued / {busy['running']} running at the start, "
          f"{after['queued']} / {after['running']} at the end):")  # fmt: skip
    print(f"  JSON board: p50 {statistics.median(json_board) * 1e3:.1f} ms, p95 {_p95(json_board) * 1e3:.1f} ms "
          f"({len(json_board)} GETs)   (budget p95 50 ms)")  # fmt: skip
    print(f"  HTML board: p50 {statistics.median(html_board) * 1e3:.1f} ms, p95 {_p95(html_board) * 1e3:.1f} ms "
          f"({len(html_board)} GETs)")  # fmt: skip
    print(f"board of {rows} submissions: HTML page (100 rows) median {statistics.median(big_html) * 1e3:.0f} ms "
          f"(budget 100 ms), first read after the rows changed {first_html * 1e3:.0f} ms; JSON of every row median "
          f"{statistics.median(big_json) * 1e3:.0f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
