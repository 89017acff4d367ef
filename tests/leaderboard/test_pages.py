"""The live server's pages and read routes: boards in headless Chromium, no future served anywhere, sessions,
admin views, re-scoring, the token slow-down, logs without tokens."""

import hashlib
import io
import re
import subprocess
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_site import Live
from matplotlib.image import imread

from realim.benchmark.hidden import hidden_truth
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.leaderboard.auth import SlowDown

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
         "--disable-background-networking", "--hide-scrollbars"]  # fmt: skip


def _chromium(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["timeout", "90", str(CHROMIUM), *FLAGS, *args], capture_output=True, text=True,
                          check=False, timeout=120)  # fmt: skip


@pytest.mark.skipif(not CHROMIUM.is_file(), reason="headless Chromium is not installed")
def test_the_board_renders_in_headless_chromium(live: Live, tmp_path: Path) -> None:
    url = f"{live.url}/phases/open"
    dom = _chromium("--dump-dom", url).stdout
    with live.client() as c:
        rows = c.get("/api/v1/phases/open/board").json()["rows"]
    assert rows
    body = dom[dom.index("<tbody>") : dom.index("</tbody>")]
    cells = re.findall(r"<tr>(.*?)</tr>", body, flags=re.S)
    assert len(cells) == len(rows)
    for row, html in zip(rows, cells, strict=True):  # each row in rank order, with its figures
        assert f"/submissions/{row['submission']}" in html
        assert f"{row['values']['path_mm.mean3s']:.1f}" in html
    assert "lower is better" in dom and 'class="primary"' in dom
    shot = tmp_path / "board.png"
    _chromium(f"--screenshot={shot}", "--window-size=1280,900", url)
    pixels = imread(shot)
    assert pixels.shape[0] >= 800 and pixels.shape[1] == 1280
    assert float(pixels[..., :3].std()) > 0.05  # not blank: text, header colours and the highlighted column


def test_sorting_by_any_column_keeps_missing_values_last(live: Live) -> None:
    with live.client(live.team_b) as c:  # a path-only file: its pose figures are missing, never zero
        r = c.post("/api/v1/phases/open/submissions", content=live.path_only("cv").read_bytes())
        assert r.status_code == 202, r.text
        sid = r.json()["submission"]
    live.wait_idle()
    with live.client() as c:
        rows = c.get("/api/v1/phases/open/board").json()["rows"]
        mine = next(r for r in rows if r["submission"] == sid)
        assert mine["values"]["pose_mm.1.0s"] is None and mine["values"]["path_mm.mean3s"] is not None
        assert "—" in c.get("/phases/open").text
        for order in ("asc", "desc"):
            rows = c.get("/api/v1/phases/open/board", params={"sort": "pose_mm.1.0s", "order": order}).json()["rows"]
            values = [r["values"]["pose_mm.1.0s"] for r in rows]
            present = [v for v in values if v is not None]
            assert present == sorted(present, reverse=order == "desc")
            assert values[len(present) :] == [None] * (len(values) - len(present))
        page = c.get("/phases/open", params={"sort": "pose_mm.1.0s", "order": "desc"}).text
        assert "▼" in page
        bad = c.get("/api/v1/phases/open/board", params={"sort": "nope"})
        assert bad.status_code == 422 and bad.json()["detail"].startswith("no column 'nope' to sort by")


def _future_points(live: Live) -> set[bytes]:
    """Every root position of every scored future of the hidden phase, as float32 bytes (a planted foot may
    rest on the same spot in a history and the future after it; the root moves on)."""
    truth = hidden_truth(open_dataset(live.dataset), live.split, "test", load_protocol("realim-v1"))
    return {row.tobytes() for row in truth.future[:, :, ROOT].astype(np.float32).reshape(-1, 3)}


def _points(a: np.ndarray) -> set[bytes]:
    """The 3D points of a served array: its roots when it holds (..., 18, 3) joints, else every triple."""
    a = a.astype(np.float32)
    pts = a[..., ROOT, :] if a.ndim >= 2 and a.shape[-2:] == (18, 3) else a
    return {row.tobytes() for row in pts.reshape(-1, 3)}


def _arrays(body: bytes) -> list[np.ndarray]:
    with zipfile.ZipFile(io.BytesIO(body)) as zf:
        return [np.load(io.BytesIO(zf.read(n)), allow_pickle=False) for n in zf.namelist()]


def _routes(live: Live) -> list[str]:
    """Every GET route of the OpenAPI document and of the pages, with every value its parameters take."""
    with live.client() as c:
        spec = c.get("/api/v1/openapi.json").json()
    with live.client(live.admin) as c:
        subs = [r["submission"] for p in ("open", "test", "closed")
                for r in c.get(f"/api/v1/phases/{p}/board", params={"subset": "all"}).json()["rows"]]  # fmt: skip
    paths = [p for p, ops in spec["paths"].items() if "get" in ops]
    paths += ["/", "/phases/{phase}", "/submissions/{submission_id}", "/team", "/admin"]
    out = [f"/submissions/{sid}/plot.svg" for sid in subs[:3]]  # one figure is like another
    for path in paths:
        for phase in ("open", "test", "closed") if "{phase}" in path else ("",):
            for sid in subs if "{submission_id}" in path else (0,):
                url = path.format(phase=phase, submission_id=sid)
                subsets = ("public", "private", "all") if "board" in path or path == "/phases/{phase}" else ("",)
                out += [f"{url}?subset={subset}" if subset else url for subset in subsets]
    return sorted(set(out))


def test_no_route_serves_a_future_or_a_ground_truth_file(live: Live) -> None:
    futures = _future_points(live)
    assert len(futures) >= 2 * 15
    truth_files = {hashlib.sha256(p.read_bytes()).hexdigest() for p in live.dataset.rglob("*") if p.is_file()}
    served_inputs = 0
    for token in (None, live.admin):  # anyone, and the admin, who sees the most
        with live.client(token) as c:
            for route in _routes(live):
                r = c.get(route)
                assert r.status_code < 500, route
                assert hashlib.sha256(r.content).hexdigest() not in truth_files, route
                if r.content[:4] == b"PK\x03\x04":
                    served_inputs += "/phases/test/" in route
                    for a in _arrays(r.content):
                        if a.dtype.kind == "f" and a.shape[-1:] == (3,):
                            assert not _points(a) & futures, f"{route} serves a scored future"
    assert served_inputs  # the hidden phase's inputs were among them


def test_a_team_logs_in_with_its_token_and_sees_its_own_failures_only(live: Live) -> None:
    with live.client(live.team_a) as c:
        r = c.post("/api/v1/phases/open/submissions", content=live.variant("zero", "team page").read_bytes())
        assert r.status_code == 202, r.text
    with live.client() as c:
        assert "Log in" in c.get("/team").text
        bad = c.post("/login", data={"token": "rlm_000000000000_nope", "next": "/team"})
        assert bad.status_code == 401 and "invalid token" in bad.text
        ok = c.post("/login", data={"token": live.team_a, "next": "https://evil.example/"}, follow_redirects=False)
        assert ok.status_code == 303 and ok.headers["location"] == "/team"  # never an open redirect
        cookie = ok.cookies.get("realim_session")
        assert cookie and live.team_a.split("_", 2)[2] not in cookie  # the browser keeps a session, not the token
        page = c.get("/team").text
        assert "Team team A" in page and "Quota" in page
        mine = re.findall(r'href="/submissions/(\d+)"', page)
        assert mine
    with live.client(live.team_b) as c:
        for sid in mine:
            other = c.get(f"/api/v1/submissions/{sid}").json()
            assert "message" not in other and "metadata" not in other  # another team sees the board's part only


def test_the_submission_page_shows_every_horizon_history_and_a_plot(live: Live) -> None:
    with live.client() as c:
        row = next(r for r in c.get("/api/v1/phases/open/board").json()["rows"] if r["kind"] == "reference")
        page = c.get(f"/submissions/{row['submission']}").text
        for text in ("sha256", "parameters", "map yes", "95% interval", "final displacement", "collision rate",
                     "per building / sequence", "History", "queued", "scored"):  # fmt: skip
            assert text in page, text
        svg = c.get(f"/submissions/{row['submission']}/plot.svg")
    assert svg.headers["content-type"].startswith("image/svg+xml")
    for method in ("zero", "cv", "kalman"):
        assert method in svg.text  # beside the baselines


def test_the_admin_page_and_status_show_the_queue_and_workers(live: Live) -> None:
    with live.client() as c:
        status = c.get("/api/v1/status").json()
        assert set(status["queue"]) >= {"queued", "running", "oldest_queued_s", "workers_alive"}
        assert status["queue"]["workers_alive"] >= 1
        assert "Log in" in c.get("/admin").text
    with live.client(live.team_a) as c:
        assert c.get("/api/v1/admin/queue").status_code == 403
    with live.client(live.admin) as c:
        overview = c.get("/api/v1/admin/queue").json()
        assert overview["workers"] and overview["workers"][0]["alive"]
        c.post("/login", data={"token": live.admin, "next": "/admin"})
        page = c.get("/admin").text
    assert "Workers" in page and "Recent errors and failures" in page and "queued" in page


def test_rescoring_a_phase_keeps_each_submissions_history(live: Live) -> None:
    with live.client(live.admin) as c:
        assert c.post("/api/v1/admin/phases/closed/rescore").json()["queued"] >= 3
        live.wait_idle()
        rows = c.get("/api/v1/phases/closed/board").json()["rows"]
        sub: dict[str, Any] = c.get(f"/api/v1/submissions/{rows[0]['submission']}").json()
    assert sub["state"] == "scored" and len(sub["results"]) == 2
    assert [r["current"] for r in sub["results"]] == [False, True]
    assert sub["results"][0]["public"] == sub["results"][1]["public"]  # same code, same figures
    assert [e["state"] for e in sub["history"]][-3:] == ["queued", "running", "scored"]


def test_repeated_bad_tokens_are_slowed_down(live: Live) -> None:
    app = live.app
    saved = app.state.ctx.slowdown
    app.state.ctx.slowdown = SlowDown(free=2, base_s=0.4)
    try:
        with live.client("rlm_000000000000_guess") as c:
            times = []
            for _ in range(4):
                t0 = time.perf_counter()
                assert c.get("/api/v1/me").status_code == 401
                times.append(time.perf_counter() - t0)
        with live.client(live.team_a) as c:
            t0 = time.perf_counter()
            assert c.get("/api/v1/me").status_code == 200
            valid_s = time.perf_counter() - t0
    finally:
        app.state.ctx.slowdown = saved
    assert max(times[:2]) < 0.3 and times[2] >= 0.4 and times[3] >= 0.8  # doubling after two free tries
    assert valid_s < 0.3  # a valid token from the same address is never held


def test_tokens_never_appear_in_the_logs(live: Live) -> None:
    secrets = [t.split("_", 2)[2] for t in (live.admin, live.team_a, live.team_b)]
    logs = b"".join(p.read_bytes() for p in live.site.logs_dir.iterdir())
    assert b"POST /api/v1/phases/open/submissions" in logs  # the access log is there
    for secret in secrets:
        assert secret.encode() not in logs
