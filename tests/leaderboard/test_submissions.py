"""Submitting to a live server: scored with `realim score`'s figures, every refusal, halves, limits, idempotency."""

import importlib.util
import io
import json
import re
import threading
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from live_site import Live
from sqlalchemy import func, select

from realim.benchmark.hidden import Half, score_halves
from realim.benchmark.score import score_prediction
from realim.cli import cli
from realim.leaderboard.admin import add_team, add_token, revoke
from realim.leaderboard.models import Result, Scope, Submission
from realim.leaderboard.scoring import validate_upload

UPLOAD = "/api/v1/phases/{}/submissions"


def _post(live: Live, token: str | None, phase: str, body: bytes, **headers: str) -> Any:
    with live.client(token) as c:
        return c.post(UPLOAD.format(phase), content=body, headers={"Content-Type": "application/octet-stream",
                                                                   **headers})  # fmt: skip


def _new_team(live: Live, name: str) -> str:
    db = live.site.database()
    try:
        add_team(db, name)
        return add_token(db, live.site.secret, name, Scope.PARTICIPANT)
    finally:
        db.dispose()


def _snapshot(live: Live, token: str, phase: str) -> tuple[Any, ...]:
    """Everything a refusal must leave unchanged: stored files, files in flight, rows, the team's quota."""
    db = live.site.database()
    try:
        with db.session() as session:
            rows = session.scalar(select(func.count()).select_from(Submission))
    finally:
        db.dispose()
    with live.client(token) as c:
        q = c.get(f"/api/v1/phases/{phase}/limits").json()
    store = live.store()
    return tuple(store.stored()), sorted(p.name for p in store.incoming.iterdir()), rows, q


def _wait_scored(live: Live, token: str, sid: int) -> dict[str, Any]:
    live.wait_idle()
    with live.client(token) as c:
        sub: dict[str, Any] = c.get(f"/api/v1/submissions/{sid}").json()
    assert sub["state"] == "scored", sub
    return sub


def test_a_submission_is_scored_with_exactly_the_figures_of_realim_score(live: Live, tmp_path: Path) -> None:
    pred = live.prediction("cv")
    r = _post(live, live.team_a, "open", pred.read_bytes())
    assert r.status_code == 202, r.text
    sid = r.json()["submission"]
    sub = _wait_scored(live, live.team_a, sid)
    out = tmp_path / "score.json"
    res = CliRunner().invoke(cli, ["score", str(pred), "--dataset", str(live.dataset), "--split", live.split,
                                   "--set", "val", "--json", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    expected = json.loads(out.read_text())
    assert sub["public"] == expected  # no private half in this phase: the public figures are the whole set's
    with live.client() as c:
        board = c.get("/api/v1/phases/open/board").json()
    row = next(r for r in board["rows"] if r["submission"] == sid)
    assert row["team"] == "team A"
    assert row["values"]["path_mm.mean3s"] == expected["path_mm"]["mean3s"]
    for label, value in expected["pose_mm"].items():
        assert row["values"][f"pose_mm.{label}"] == value
    assert row["values"]["final_displacement_mm"] == expected["final_displacement_mm"]
    assert row["values"]["collision_rate"] == expected["collision_rate"]["prediction"]


def test_a_hidden_phase_scores_its_halves_with_the_benchmark_layers_functions(live: Live) -> None:
    pred_path = live.prediction("cv", "test")
    token = _new_team(live, "halves team")
    r = _post(live, token, "test", pred_path.read_bytes())
    assert r.status_code == 202, r.text
    sid = r.json()["submission"]
    sub = _wait_scored(live, token, sid)
    ps = live.phase_set("test")
    assert ps.halves is not None and ps.halves.public and ps.halves.private
    pred = validate_upload(pred_path, ps, max_bytes=1 << 30)
    halves = score_halves(pred, ps.truth, ps.protocol, ps.halves)
    assert sub["public"] == json.loads(json.dumps(halves[Half.PUBLIC]))
    assert "private" not in sub and "record" not in sub  # not before the close, not even to the team
    db = live.site.database()
    with db.session() as session:
        result = session.get_one(Result, session.get_one(Submission, sid).result_id)
        assert result.record == json.loads(json.dumps(score_prediction(pred, ps.truth, ps.protocol)))
        assert result.private == json.loads(json.dumps(halves[Half.PRIVATE]))
    db.dispose()
    assert set(sub["public"]["per_sequence"]) == set(ps.halves.public)


def test_the_hosted_baselines_and_reference_are_on_every_board_badged(live: Live) -> None:
    with live.client() as c:
        for phase in ("open", "test"):
            rows = c.get(f"/api/v1/phases/{phase}/board").json()["rows"]
            hosted = {r["method"]: r["kind"] for r in rows if r["team"] == "realim (hosted)"}
            assert {hosted["zero"], hosted["cv"], hosted["kalman"]} == {"baseline"}
            reference = [m for m, k in hosted.items() if k == "reference"]
            if importlib.util.find_spec("torch") is not None:  # seeding skips the reference model without torch
                assert reference and "PathNet" in reference[0]
        html = c.get("/phases/open").text
    assert '<span class="badge baseline">baseline</span>' in html
    assert '<span class="badge reference">reference</span>' in html or importlib.util.find_spec("torch") is None


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _pickled_npz() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
    return _zip({"window_id.npy": buf.getvalue()})


REFUSALS = [
    # (case, token key, phase, body maker, status, message pattern)
    ("no token", None, "open", "cv", 401, r"^no token: send the header 'Authorization: Bearer <token>'"),
    ("bad token", "bad", "open", "cv", 401, r"^invalid token: ask the host for a new one$"),
    ("malformed token", "malformed", "open", "cv", 401, r"^malformed token"),
    ("revoked token", "revoked", "open", "cv", 401, r"^token [0-9a-f]{12} was revoked on .* UTC; ask the host"),
    ("over a limit", "limited", "one", "zero", 429, r"^over the limit: the phase allows 1 submissions per team"),
    ("over the size cap", "fresh", "open", "big", 413, r"over the 1 MiB cap of phase 'open'$"),
    ("not an npz", "fresh", "open", "junk", 422, r"^upload: not a readable npz \(no zip archive header\)$"),
    ("pickled content", "fresh", "open", "pickle", 422, r"^upload: member 'window_id.npy' holds Python objects"),
    ("another protocol", "fresh", "open", "paper", 422, r"^upload: made for protocol 'paper', scoring 'realim-v1'"),
    ("another split", "fresh", "open", "default", 422, r"^upload: metadata.split is 'default', scoring split"),
    ("oracle file", "fresh", "open", "oracle", 422, r"^upload: metadata marks it an oracle file"),
    ("phase closed", "fresh", "closed", "cv", 403, r"^phase 'closed' closed at 2026-01-02 00:00 UTC"),
    ("unknown phase", "fresh", "nope", "cv", 404, r"^no phase 'nope' \(this site has: "),
    ("empty body", "fresh", "open", "empty", 422, r"^empty upload"),
]


def _body(live: Live, kind: str) -> bytes:
    if kind in ("cv", "zero", "oracle"):
        return live.prediction(kind).read_bytes()
    if kind == "paper":
        return live.prediction("cv", protocol="paper").read_bytes()
    if kind == "default":
        return live.prediction("cv", split="default").read_bytes()
    return {"big": b"\0" * (3 << 19), "junk": b"GIF89a" + bytes(range(256)) * 8, "pickle": _pickled_npz(),
            "empty": b""}[kind]  # fmt: skip


@pytest.mark.parametrize(("case", "who", "phase", "body", "status", "pattern"), REFUSALS, ids=[r[0] for r in REFUSALS])
def test_every_refusal_has_its_status_one_line_and_costs_nothing(
    live: Live, case: str, who: str | None, phase: str, body: str, status: int, pattern: str
) -> None:
    watcher = _new_team(live, f"refusal {case}")
    token: str | None = watcher
    if who == "bad":
        token = watcher[:-4] + "AAAA"
    elif who == "malformed":
        token = "not-a-token"
    elif who == "revoked":
        token = _new_team(live, f"revoked {case}")
        db = live.site.database()
        revoke(db, token.split("_")[1])
        db.dispose()
    elif who is None:
        token = None
    if who == "limited":
        first = _post(live, watcher, "one", live.prediction("cv").read_bytes())
        assert first.status_code == 202, first.text
        live.wait_idle()  # its scoring changes the in-flight count; the refusal must change nothing
    quota_phase = "open" if phase == "nope" else phase
    before = _snapshot(live, watcher, quota_phase)
    response = _post(live, token, phase, _body(live, body))
    assert response.status_code == status, response.text
    detail = response.json()["detail"]
    assert "\n" not in detail and re.search(pattern, detail), detail
    assert str(live.site.root) not in detail  # never a server-side path
    assert _snapshot(live, watcher, quota_phase) == before


def test_concurrent_uploads_cannot_pass_a_limit_together(live: Live) -> None:
    token = _new_team(live, "racers")
    bodies = [live.variant(m, f"race {i}").read_bytes() for i, m in enumerate(["zero", "cv", "kalman"] * 2)]
    answers: list[int] = []

    def go(body: bytes) -> None:
        answers.append(_post(live, token, "one", body).status_code)

    threads = [threading.Thread(target=go, args=(b,)) for b in bodies]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(answers) == [202] + [429] * (len(bodies) - 1)


def test_a_retried_upload_with_the_same_idempotency_key_returns_the_first_submission(live: Live) -> None:
    token = _new_team(live, "retrier")
    body = live.prediction("zero").read_bytes()
    first = _post(live, token, "open", body, **{"Idempotency-Key": "k-1"})
    again = _post(live, token, "open", body, **{"Idempotency-Key": "k-1"})
    assert first.status_code == 202 and again.status_code == 200
    assert again.json()["submission"] == first.json()["submission"] and again.json()["replayed"] is True
    assert again.json()["quota"]["total_left"] == first.json()["quota"]["total_left"]
    other = _post(live, token, "open", live.prediction("cv").read_bytes(), **{"Idempotency-Key": "k-1"})
    assert other.status_code == 409 and "with other content" in other.json()["detail"]
    twin = _post(live, token, "open", body)
    assert twin.status_code == 409 and "already submitted as" in twin.json()["detail"]


def test_limits_tell_the_remaining_count_and_when_the_next_slot_opens(live: Live) -> None:
    token = _new_team(live, "counter")
    with live.client(token) as c:
        q0 = c.get("/api/v1/phases/one/limits").json()
    assert q0["remaining"] == 1 and q0["next_slot_at"] is None
    assert _post(live, token, "one", live.prediction("zero").read_bytes()).status_code == 202
    with live.client(token) as c:
        q1 = c.get("/api/v1/phases/one/limits").json()
    assert q1["remaining"] == 0 and q1["total_left"] == 0 and "allows 1 submissions" in q1["reason"]


def test_the_private_half_is_invisible_to_participants_until_the_close(live: Live) -> None:
    with live.client(live.team_a) as c:
        r = c.get("/api/v1/phases/test/board", params={"subset": "private"})
        assert r.status_code == 403 and "shown after it closes" in r.json()["detail"]
        assert c.get("/api/v1/phases/test/board", params={"subset": "all"}).status_code == 403
        assert c.get("/api/v1/phases/test/board.csv", params={"subset": "private"}).status_code == 403
        assert c.get("/phases/test", params={"subset": "private"}).status_code == 403
    with live.client() as c:
        assert c.get("/api/v1/phases/test/board", params={"subset": "private"}).status_code == 403
        rows = c.get("/api/v1/phases/closed/board", params={"subset": "private"}).json()["rows"]
        assert rows  # closed: the private half is public
        hosted = c.get(f"/api/v1/submissions/{rows[0]['submission']}").json()
        assert hosted["private"] is not None
    with live.client(live.admin) as c:
        admin_rows = c.get("/api/v1/phases/test/board", params={"subset": "private"}).json()["rows"]
    assert admin_rows and all(r["values"]["path_mm.mean3s"] is not None for r in admin_rows)


def test_the_csv_board_equals_the_stored_scores(live: Live) -> None:
    with live.client() as c:
        text = c.get("/api/v1/phases/open/board.csv").text
    lines = text.strip().split("\n")
    head = lines[0].split(",")
    db = live.site.database()
    with db.session() as session:
        for line in lines[1:]:
            cells = dict(zip(head, line.split(","), strict=True))
            sub = session.get_one(Submission, int(cells["submission"]))
            stored = session.get_one(Result, sub.result_id).public
            for key in head[9:]:  # every figure column: "path_mm.0.5s", ..., "final_displacement_mm", ...
                group, _, label = key.partition(".")
                value = stored[group][label] if label and stored[group] else stored[group]
                if group == "collision_rate":
                    value = stored["collision_rate"]["prediction"]
                assert cells[key] == ("" if value is None else repr(value)), key
                assert value is None or float(cells[key]) == value
    db.dispose()
    ranks = [int(line.split(",")[0]) for line in lines[1:]]
    assert ranks == list(range(1, len(ranks) + 1))
    means = [float(line.split(",")[head.index("path_mm.mean3s")]) for line in lines[1:]]
    assert means == sorted(means)


def test_realim_submit_waits_prints_the_table_and_the_rank(live: Live) -> None:
    token = _new_team(live, "cli team")
    pred = live.prediction("kalman")
    runner = CliRunner()
    res = runner.invoke(cli, ["submit", str(pred), "--server", live.url, "--token", token, "--phase", "open",
                              "--wait", "--quiet"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert re.search(r"accepted as submission \d+", res.output)
    assert "path (mm)" in res.output and re.search(r"rank \d+ on the public board of phase open", res.output)
    again = runner.invoke(cli, ["submit", str(pred), "--server", live.url, "--token", token, "--phase", "open",
                                "--quiet"])  # fmt: skip
    assert again.exit_code == 2 and "server refused (409)" in again.output
    listed = runner.invoke(cli, ["submissions", "--server", live.url, "--token", token])
    assert listed.exit_code == 0 and "scored" in listed.output and "quota open:" in listed.output
    shown = runner.invoke(cli, ["leaderboard", "show", live.url, "--phase", "open"])
    assert shown.exit_code == 0 and "kalman" in shown.output and "[baseline]" in shown.output
