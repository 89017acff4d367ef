"""Attacks on the live server, refused: hostile uploads (with the web process's peak memory measured), other teams'
private results and failure messages, path tricks towards the truth, the secret, the database and the store,
token guessing, and SQL-looking input in every parameter.

The hostile uploads go to a real web process of the live site (`realim leaderboard serve`, no workers) whose
peak resident memory (VmHWM in /proc/PID/status) is read before and after them. Requests that send bad tokens
come from an address of their own on the loopback network (127.0.0.x), so the slow-down they earn does not
reach the other tests, which all come from 127.0.0.1.
"""

import http.client
import io
import pickle
import re
import select
import socket
import struct
import uuid
import zlib
from collections.abc import Callable, Iterator
from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest
from live_site import Live
from sqlalchemy import func, inspect
from sqlalchemy import select as sql_select
from sqlalchemy.orm import Session
from test_submissions import _new_team, _snapshot, _zip

from realim.benchmark.prediction import read_prediction, write_prediction
from realim.leaderboard.models import Phase, Result, State, Submission, Team, Token
from realim.leaderboard.queue import event
from realim.leaderboard.server import Spawned, spawn
from realim.leaderboard.web import SESSION_COOKIE

UPLOAD = "/api/v1/phases/{}/submissions"
RSS_BOUND_MB = 32.0  # growth of the web process's peak memory that the hostile uploads may cause
STREAM_BYTES = 4 << 30  # the body without a length: 4 GiB, if the server never stopped reading it


# --- the web process and its memory ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def web(live: Live) -> Iterator[Spawned]:
    """A second web process of the live site, in a process of its own, with the phase sets it validates against
    loaded (a file of another split is read in full, then refused)."""
    served = spawn(live.site.root, workers=0)
    try:
        token = _new_team(live, f"warm-up {uuid.uuid4().hex[:6]}")
        for phase in ("open", "test"):
            body = live.prediction("cv", split="default").read_bytes()
            r = httpx.post(served.url + UPLOAD.format(phase), content=body, headers=_auth(token), timeout=120)
            assert r.status_code == 422, r.text
        yield served
    finally:
        served.stop()


def _peak_rss_mb(pid: int) -> float:
    """A process's peak resident memory so far (VmHWM), MiB."""
    status = Path(f"/proc/{pid}/status").read_text()
    found = re.search(r"^VmHWM:\s+(\d+) kB$", status, re.MULTILINE)
    assert found, status
    return int(found.group(1)) / 1024


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}", "Content-Type": "application/octet-stream"}


# --- hostile files ----------------------------------------------------------------------------------------------


def _npy_header(shape: tuple[int, ...], descr: str = "<f4") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=True)
    return buf.getvalue()


@cache
def _zip_bomb(unpacked_mib: int) -> bytes:
    """An .npz whose one member, joints.npy (float32, honest header), inflates to `unpacked_mib` MiB from about a
    thousandth of that: one deflated MiB of zeros, byte-aligned by a full flush, repeated (built by hand: deflating
    the zeros themselves would take seconds per GiB)."""
    name = b"joints.npy"
    header = _npy_header((unpacked_mib << 18,))  # 4-byte floats: unpacked_mib MiB of data
    zeros = bytes(1 << 20)
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = co.compress(header) + co.flush(zlib.Z_FULL_FLUSH)
    block = co.compress(zeros) + co.flush(zlib.Z_FULL_FLUSH)  # the compressor starts afresh after a full flush
    stream = head + block * unpacked_mib + co.flush()
    crc = zlib.crc32(header)
    for _ in range(unpacked_mib):
        crc = zlib.crc32(zeros, crc)
    usize = len(header) + (unpacked_mib << 20)
    local = struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0, crc, len(stream), usize, len(name), 0) + name
    central = struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0, crc, len(stream), usize, len(name),
                          0, 0, 0, 0, 0, 0) + name  # fmt: skip
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 1, 1, len(central), len(local) + len(stream), 0)
    return local + stream + central + end


HOSTILE: list[tuple[str, str, Callable[[], bytes], str]] = [
    # (case, phase, body, message pattern); every one is a 422 with nothing stored and no quota spent
    ("zip bomb", "test", lambda: _zip_bomb(1024), r"^upload: its arrays unpack to 1024 MiB, over the 256 MiB limit"),
    ("member not .npy", "open", lambda: _zip({"window_id.npy": _npy(np.array(["w"])), "notes.txt": b"hello"}),
     r"^upload: member 'notes.txt' is not a \.npy array"),
    ("object array", "open", lambda: _zip({"window_id.npy": _npy(np.array([{"evil": 1}], dtype=object))}),
     r"^upload: member 'window_id.npy' holds Python objects \(a pickle\)"),
    ("pickle in an .npy member", "open", lambda: _zip({"joints.npy": pickle.dumps({"evil": 1})}),
     r"^upload: member 'joints.npy' is not a readable \.npy array"),
    ("a bare pickle", "open", lambda: pickle.dumps({"window_id": ["w"]}),
     r"^upload: not a readable npz \(no zip archive header\)$"),
    ("absurd shape", "open", lambda: _zip({"joints.npy": _npy_header((10**12, 15, 18, 3)) + bytes(64)}),
     r"^upload: member 'joints.npy' declares float32 \(1000000000000, 15, 18, 3\) \(3240000000000000 bytes\) but "
     r"holds 64 bytes"),
    ("too many members", "open", lambda: _zip({f"a{i}.npy": _npy(np.zeros(1)) for i in range(40)}),
     r"^upload: 40 members in the archive"),
]  # fmt: skip


def _post_hostile(url: str, token: str, phase: str, body: bytes) -> httpx.Response:
    return httpx.post(url + UPLOAD.format(phase), content=body, headers=_auth(token), timeout=120)


def _stream_until_answered(url: str, token: str, phase: str, total_bytes: int) -> tuple[int, str, int]:
    """POST a chunked body (no Content-Length) of up to `total_bytes` zeros, stopping as soon as the server
    answers; returns the status, the body and the bytes sent."""
    parts = urlsplit(url)
    host, port = parts.hostname or "127.0.0.1", parts.port or 80
    sock = socket.create_connection((host, port), timeout=60)
    head = (f"POST {UPLOAD.format(phase)} HTTP/1.1\r\nHost: {host}:{port}\r\nAuthorization: Bearer {token}\r\n"
            "Content-Type: application/octet-stream\r\nTransfer-Encoding: chunked\r\n\r\n")  # fmt: skip
    sock.sendall(head.encode())
    chunk = 1 << 18
    frame = memoryview(f"{chunk:x}\r\n".encode() + bytes(chunk) + b"\r\n")
    sent, pending = 0, frame[:0]
    sock.setblocking(False)
    while sent < total_bytes:
        readable, writable, _ = select.select([sock], [sock], [], 30)
        if readable or not writable:
            break  # the server answered (or stopped reading for good)
        pending = pending or frame
        n = sock.send(pending)
        pending, sent = pending[n:], sent + n
    sock.setblocking(True)
    response = http.client.HTTPResponse(sock)
    response.begin()
    body = response.read().decode()
    sock.close()
    return response.status, body, sent


@pytest.mark.parametrize(("case", "phase", "body", "pattern"), HOSTILE, ids=[h[0] for h in HOSTILE])
def test_a_hostile_upload_is_refused_early_with_one_line_and_costs_nothing(
    live: Live, web: Spawned, case: str, phase: str, body: Callable[[], bytes], pattern: str
) -> None:
    token = _new_team(live, f"hostile {case}")
    before = _snapshot(live, token, phase)
    r = _post_hostile(web.url, token, phase, body())
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert "\n" not in detail and re.search(pattern, detail), detail
    assert _snapshot(live, token, phase) == before


def test_a_body_without_a_length_is_cut_off_at_the_cap(live: Live, web: Spawned) -> None:
    token = _new_team(live, "endless streamer")
    before = _snapshot(live, token, "open")
    status, body, sent = _stream_until_answered(web.url, token, "open", STREAM_BYTES)
    assert status == 413, body
    assert re.fullmatch(r'\{"detail":"upload is over the 1 MiB cap of phase \'open\'"\}', body), body
    assert sent < 64 << 20  # the 1 MiB cap plus what the sockets' buffers held: the server stopped reading
    assert _snapshot(live, token, "open") == before


def test_the_web_process_memory_stays_bounded_under_hostile_uploads(live: Live, web: Spawned) -> None:
    """Peak RSS of the web process: every hostile upload above plus the endless body add under RSS_BOUND_MB."""
    token = _new_team(live, "memory prober")
    before_mb = _peak_rss_mb(web.process.pid)
    for _case, phase, body, _pattern in HOSTILE:
        assert _post_hostile(web.url, token, phase, body()).status_code == 422
    assert _stream_until_answered(web.url, token, "open", STREAM_BYTES)[0] == 413
    after_mb = _peak_rss_mb(web.process.pid)
    print(f"web process peak RSS: {before_mb:.1f} MiB after warm-up, {after_mb:.1f} MiB after the hostile uploads")
    assert after_mb - before_mb < RSS_BOUND_MB, (before_mb, after_mb)


# --- what other teams may see -----------------------------------------------------------------------------------


def _floats(tree: Any) -> set[float]:
    if isinstance(tree, dict):
        return set().union(*(_floats(v) for v in tree.values())) if tree else set()
    if isinstance(tree, list):
        return set().union(*(_floats(v) for v in tree)) if tree else set()
    return {tree} if isinstance(tree, float) else set()


def _unique_forecast(live: Live, out: Path) -> Path:
    """The hidden phase's constant-velocity file with a few centimetres of noise on every joint: figures no other
    file has (the hosted baselines' private halves are public in the closed phase, on the same sequences)."""
    ps = live.phase_set("test")
    pred = read_prediction(live.prediction("cv", "test"), protocol=ps.protocol, expected_ids=ps.window_ids)
    noise = np.random.default_rng(15).normal(0.0, 0.03, size=pred.joints.shape).astype(np.float32)  # reproducible
    write_prediction(out, replace(pred, joints=pred.joints + noise))  # every joint: the pose errors change too
    return out


def _plant_failure(live: Live, secret_message: str, folder: Path) -> tuple[int, set[float]]:
    """A team with a scored submission in the hidden phase and a failed one whose message is `secret_message`;
    returns the failed one's id and the figures only its private half and whole-set record hold."""
    token = _new_team(live, f"victim {uuid.uuid4().hex[:6]}")
    unique = _unique_forecast(live, folder / "unique.npz")
    with live.client(token) as c:
        scored = c.post(UPLOAD.format("test"), content=unique.read_bytes()).json()
        failed = c.post(UPLOAD.format("open"), content=live.prediction("zero").read_bytes()).json()
    live.wait_idle()
    db = live.site.database()
    try:
        with db.write_session() as session:
            failed_id = int(failed["submission"])
            sub = session.get_one(Submission, failed_id)
            sub.state, sub.message, sub.result_id = State.FAILED.value, secret_message, None
            event(session, failed_id, State.FAILED, secret_message)
            result = session.get_one(Result, session.get_one(Submission, scored["submission"]).result_id)
            private = (_floats(result.private) | _floats(result.record)) - _floats(result.public)
            # a leak is a figure of this file alone: those of the truth alone are on the hosted rows' public pages
            # of the closed phase by design, and one of another file's figures may equal one of these by chance
            for other in session.scalars(sql_select(Result).where(Result.id != result.id)):
                private -= _floats(other.record) | _floats(other.public) | _floats(other.private)
    finally:
        db.dispose()
    return failed_id, {f for f in private if abs(f) > 1.0}  # 0.0, 1.0, rates: in every body; figures are unique


def _numbers(text: str) -> set[float]:
    """The decimal numbers written in a JSON or CSV body (a figure's digits inside a longer number are not it)."""
    return {float(token) for token in re.findall(r"(?<![\w.])-?\d+\.\d+(?:[eE][-+]?\d+)?(?![\w.])", text)}


def _max_id(live: Live) -> int:
    db = live.site.database()
    try:
        with db.session() as session:
            return int(session.scalar(sql_select(func.max(Submission.id))) or 0)
    finally:
        db.dispose()


def _states(live: Live) -> dict[int, tuple[str, bool]]:
    db = live.site.database()
    try:
        with db.session() as session:
            return {s.id: (s.state, s.hidden) for s in session.scalars(sql_select(Submission))}
    finally:
        db.dispose()


def test_no_route_shows_a_team_another_teams_private_figures_or_failure_messages(live: Live, tmp_path: Path) -> None:
    secret = f"failure-{uuid.uuid4().hex}"
    failed_id, private = _plant_failure(live, secret, tmp_path)
    assert len(private) > 10  # the file's own figures, for the check below to find
    spy = _new_team(live, "spy")
    with live.client(spy) as c:
        cookie = c.post("/login", data={"token": spy}, follow_redirects=False).cookies[SESSION_COOKIE]
    states = _states(live)
    bodies: list[tuple[str, str]] = []
    with live.client(spy) as as_spy, live.client() as anyone:
        browser = live.client()
        browser.cookies.set(SESSION_COOKIE, cookie)
        for sid in range(1, _max_id(live) + 4):
            routes = [(c, f"/api/v1/submissions/{sid}") for c in (as_spy, anyone, browser)]
            routes += [(c, f"/submissions/{sid}") for c in (anyone, browser)]  # the page and the plot: the API's
            routes += [(browser, f"/submissions/{sid}/plot.svg")]  # visibility, called with the page's caller
            bodies += [(route, client.get(route).text) for client, route in routes]
            r = as_spy.delete(f"/api/v1/submissions/{sid}")
            assert r.status_code == 404, (sid, r.text)  # never the spy's: the same answer as for no submission
            assert as_spy.post(f"/api/v1/admin/submissions/{sid}/hide").status_code == 403
        lists = ["/api/v1/submissions", "/api/v1/admin/queue", "/team", "/admin", "/", "/api/v1/status"]
        for phase in ("test", "open", "closed", "one"):
            for subset in ("public", "private", "all"):
                lists += [f"/api/v1/phases/{phase}/board?subset={subset}", f"/phases/{phase}?subset={subset}",
                          f"/api/v1/phases/{phase}/board.csv?subset={subset}"]  # fmt: skip
            lists += [f"/phases/{phase}?page={n}" for n in (0, 2, 3, -1)]
        for route in lists:
            for client in (as_spy, anyone, browser):
                bodies.append((route, client.get(route).text))
        browser.close()
    assert _states(live) == {**states, **{k: v for k, v in _states(live).items() if k not in states}}
    leaks = [route for route, text in bodies if secret in text]
    assert not leaks, leaks
    json_bodies = [(route, text) for route, text in bodies if "/api/" in route]
    figure_leaks = [(route, f) for route, text in json_bodies for f in private & _numbers(text)]
    assert not figure_leaks, figure_leaks[:5]
    with live.client() as c:  # the owner does see its own message (so the check above could fail)
        owner_view = c.get(f"/api/v1/submissions/{failed_id}", headers={"Authorization": f"Bearer {live.admin}"})
    assert secret in owner_view.text


# --- path tricks ------------------------------------------------------------------------------------------------

TRICKS = [
    "..", "../secret.key", "..%2fsecret.key", "%2e%2e", "%2e%2e%2fsecret.key", "%2e%2e%2f%2e%2e%2fsite.yaml",
    "..%252fsecret.key", "%252e%252e%252fsecret.key", "%2fetc%2fpasswd", "/etc/passwd", "....//secret.key",
    "..%5csecret.key", "..\\secret.key", "test%2f..%2f..%2frealim.db", "test%00.npz", "store", "incoming",
    "realim.db", "secret.key", "site.yaml", "planted", "planted.npz", "a" * 64,
]  # fmt: skip
TEMPLATES = [
    "/api/v1/phases/{}", "/api/v1/phases/{}/inputs", "/api/v1/phases/{}/board", "/api/v1/phases/{}/board.csv",
    "/api/v1/phases/{}/limits", "/api/v1/submissions/{}", "/phases/{}", "/submissions/{}", "/submissions/{}/plot.svg",
    "/static/{}", "/api/v1/{}", "/{}", "/api/v1/phases/test/inputs/{}", "/store/{}",
]  # fmt: skip


def _raw_get(url: str, target: str, token: str) -> tuple[int, bytes]:
    """GET a request target exactly as written (no client normalises its dots or escapes)."""
    parts = urlsplit(url)
    with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 80), timeout=60) as sock:
        sock.sendall(f"GET {target} HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n"
                     "\r\n".encode())  # fmt: skip
        response = http.client.HTTPResponse(sock)
        response.begin()
        return response.status, response.read()


@pytest.fixture
def planted(live: Live) -> Iterator[dict[str, bytes]]:
    """Symlinks planted in the store and the inputs folder, pointing at the secret, the database and the truth;
    yields the bytes no answer may contain."""
    site = live.site
    secret = (site.root / "secret.key").read_bytes()
    truth = next(live.dataset.rglob("human.npz"))
    links = [site.store_dir / "aa" / f"{'a' * 64}.npz", site.store_dir / "incoming" / "planted.part",
             site.store_dir / "planted.npz", site.inputs_dir / "planted.npz"]  # fmt: skip
    targets = [site.root / "secret.key", site.root / "realim.db", truth, site.root / "site.yaml"]
    for link, target in zip(links, targets, strict=True):
        link.parent.mkdir(exist_ok=True)
        link.symlink_to(target)
    try:
        yield {
            "secret": secret,
            "secret hex": secret.hex().encode(),
            "database": b"SQLite format 3",
            "truth": truth.read_bytes()[:64],
            "site.yaml": str(live.dataset).encode(),
            "passwd": b"root:x:0:0",
        }
    finally:
        for link in links:
            link.unlink()


def test_path_tricks_reach_neither_the_truth_nor_the_secret_the_database_or_the_store(
    live: Live, planted: dict[str, bytes]
) -> None:
    answers = []
    for template in TEMPLATES:
        for trick in TRICKS:
            target = template.format(trick)
            status, body = _raw_get(live.url, target, live.admin)  # an admin token: every route answers it
            answers.append((target, status))
            assert 400 <= status < 500, (target, status, body[:200])
            for what, marker in planted.items():
                assert marker not in body, (target, what)
    assert {s for _, s in answers} <= {400, 404, 405, 422}, sorted({s for _, s in answers})


# --- token guessing and SQL-looking input -----------------------------------------------------------------------


def _from(address: str, live: Live, token: str | None = None) -> httpx.Client:
    """A client of the live server whose requests come from `address` (a 127.0.0.x of its own)."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    transport = httpx.HTTPTransport(local_address=address)
    return httpx.Client(base_url=live.url, headers=headers, timeout=60.0, transport=transport)


def _with_cookie(client: httpx.Client, value: str) -> httpx.Client:
    client.cookies.set(SESSION_COOKIE, value)
    return client


def _own_address() -> str:
    return f"127.0.{uuid.uuid4().int % 200 + 20}.{uuid.uuid4().int % 250 + 2}"


def test_token_guessing_is_slowed_and_a_valid_token_is_not_held(live: Live) -> None:
    address = _own_address()
    guess = live.team_a[:-6] + "guess0"
    times = []
    with _from(address, live) as c:
        for k in range(8):
            r = c.get("/api/v1/me", headers={"Authorization": f"Bearer {guess[:-1]}{k}"})
            assert r.status_code == 401 and r.json()["detail"] == "invalid token: ask the host for a new one"
            times.append(r.elapsed.total_seconds())
        valid = c.get("/api/v1/me", headers={"Authorization": f"Bearer {live.team_b}"})
    assert valid.status_code == 200 and valid.json()["team"] == "team B"
    assert max(times[:5]) < 0.5, times  # the first five refusals are free (honest typos)
    for k, at_least_s in ((5, 0.5), (6, 1.0), (7, 2.0)):  # then 0.5 s, doubling
        assert times[k] >= at_least_s, times
    assert valid.elapsed.total_seconds() < 0.5, valid.elapsed  # the same address, a valid token: never held
    with _from(_own_address(), live) as c:  # another address is not slowed by this one's guesses
        assert c.get("/api/v1/me", headers={"Authorization": f"Bearer {guess}"}).elapsed.total_seconds() < 0.5


SQL = ["' OR 1=1 --", "1; DROP TABLE submissions; --", '" OR ""="', "1' UNION SELECT secret_hash FROM tokens --",
       "test'; UPDATE phases SET per_day=1000 --"]  # fmt: skip


def _database_state(session: Session) -> dict[str, Any]:
    """What an injection would change: the tables, and the rows no request here may touch."""
    return {
        "tables": sorted(inspect(session.connection()).get_table_names()),
        "teams": [tuple(t) for t in session.execute(sql_select(Team.id, Team.name).order_by(Team.id))],
        "tokens": [tuple(t) for t in session.execute(sql_select(Token.id, Token.secret_hash, Token.revoked_at))],
        "phases": [tuple(p) for p in session.execute(sql_select(Phase.name, Phase.per_day, Phase.total))],
        "submissions": session.scalar(sql_select(func.count()).select_from(Submission)),
    }


def test_sql_looking_input_in_every_parameter_is_inert(live: Live) -> None:
    team = _new_team(live, "injector")
    live.wait_idle()
    db = live.site.database()
    with db.session() as session:
        before = _database_state(session)
    statuses: dict[str, int] = {}
    with (
        _from(_own_address(), live, team) as c,
        _from(_own_address(), live, live.admin) as admin,
        _from(_own_address(), live) as browser,
    ):
        for s in SQL:
            requests = {
                "phase": c.get(f"/api/v1/phases/{s}"), "inputs": c.get(f"/api/v1/phases/{s}/inputs"),
                "board": c.get(f"/api/v1/phases/{s}/board"), "csv": c.get(f"/api/v1/phases/{s}/board.csv"),
                "limits": c.get(f"/api/v1/phases/{s}/limits"), "page": c.get(f"/phases/{s}"),
                "upload": c.post(UPLOAD.format(s), content=b"PK"),
                "sort": c.get("/api/v1/phases/test/board", params={"sort": s}),
                "order": c.get("/api/v1/phases/test/board", params={"order": s}),
                "subset": c.get("/api/v1/phases/test/board.csv", params={"subset": s}),
                "page sort": c.get("/phases/test", params={"sort": s, "order": s, "page": s}),
                "id": c.get(f"/api/v1/submissions/{s}"), "id page": c.get(f"/submissions/{s}"),
                "cancel": c.delete(f"/api/v1/submissions/{s}"),
                "hide": admin.post("/api/v1/admin/submissions/1/hide", params={"hidden": s}),
                "rescore": admin.post(f"/api/v1/admin/phases/{s}/rescore"),
                "bearer": c.get("/api/v1/me", headers={"Authorization": f"Bearer {s}"}),
                "login": c.post("/login", data={"token": s, "next": s}, follow_redirects=False),
                "cookie": _with_cookie(browser, s).get("/team"),
                "key": c.post(UPLOAD.format("nope"), content=b"PK", headers={"Idempotency-Key": s}),
            }  # fmt: skip
            for name, r in requests.items():
                assert r.status_code < 500, (name, s, r.text[:200])
                statuses[f"{name} {s}"] = r.status_code
            assert requests["phase"].status_code == 404 and requests["rescore"].status_code == 404
        # the key is stored as the text it is, and replays the same submission
        body = live.variant("zero", "injector").read_bytes()
        first = c.post(UPLOAD.format("open"), content=body, headers={"Idempotency-Key": SQL[1]})
        again = c.post(UPLOAD.format("open"), content=body, headers={"Idempotency-Key": SQL[1]})
    assert first.status_code == 202 and again.status_code == 200, (first.text, again.text)
    assert again.json()["submission"] == first.json()["submission"]
    with db.session() as session:
        after = _database_state(session)
        key = session.get_one(Submission, first.json()["submission"]).idempotency_key
    db.dispose()
    assert key == SQL[1]
    assert after == {**before, "submissions": before["submissions"] + 1}
    assert statuses["board ' OR 1=1 --"] == 404 and statuses["sort ' OR 1=1 --"] == 422
