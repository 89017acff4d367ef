"""Paired verdicts on the live site: a submission's page against the reference and the best baseline, and the
board's mark on rows not distinguishable from the row above."""

import re
from dataclasses import replace
from html import unescape
from pathlib import Path
from typing import Any

import numpy as np
from live_site import Live

from realim.benchmark.compare import compare_predictions
from realim.benchmark.prediction import Prediction, read_prediction, write_prediction
from realim.benchmark.protocol import load_protocol
from realim.leaderboard.admin import add_team, add_token
from realim.leaderboard.models import Scope

UPLOAD = "/api/v1/phases/open/submissions"


def _submit(live: Live, team: str, path: Path) -> int:
    db = live.site.database()
    try:
        add_team(db, team)
        token = add_token(db, live.site.secret, team, Scope.PARTICIPANT)
    finally:
        db.dispose()
    with live.client(token) as c:
        r = c.post(UPLOAD, content=path.read_bytes(), headers={"Content-Type": "application/octet-stream"})
    assert r.status_code == 202, r.text
    live.wait_idle()
    sid: int = r.json()["submission"]
    return sid


def _read(live: Live, path: Path) -> Prediction:
    return read_prediction(path, protocol=load_protocol("realim-v1"), expected_ids=live.phase_set("open").window_ids)


def _standings(live: Live, sid: int) -> list[tuple[int, str, str]]:
    """(other submission, verdict, interval text) of each row of the page's standings table."""
    with live.client() as c:
        html = c.get(f"/submissions/{sid}").text
    table = re.search(r'<table id="standings">(.*?)</table>', html, re.S)
    assert table is not None, "the page has no standings table"
    rows = re.findall(r'href="/submissions/(\d+)".*?<td class="text verdict">(.*?) at 95 %.*?<td>\[(.*?)\]</td>',
                      table.group(1), re.S)  # fmt: skip
    return [(int(o), unescape(v), i) for o, v, i in rows]


def _expected(live: Live, mine: Path, other_sid: int) -> dict[str, Any]:
    """The verdict `realim compare` gives from the two files (not from the stored errors the page reads)."""
    ps = live.phase_set("open")
    with live.client() as c:
        sha = c.get(f"/api/v1/submissions/{other_sid}").json()["sha256"]
    other = _read(live, live.store().path_of(sha))
    record = compare_predictions(_read(live, mine), other, ps.truth, ps.protocol)
    row: dict[str, Any] = dict(record["path_mm"][record["primary"]["label"]] or {})
    return row


def _board(live: Live) -> list[tuple[int, bool]]:
    """(submission, marked) of each row of the open phase's public board, in rank order."""
    with live.client() as c:
        html = c.get("/phases/open").text
    body = html.split("<tbody>", 1)[1]
    rows = re.findall(r"<tr><td class=\"text\">\d+( <span class=\"tie\")?.*?href=\"/submissions/(\d+)\"", body, re.S)
    return [(int(s), bool(m)) for m, s in rows]


def test_verdicts_tell_a_real_difference_from_noise(live: Live, tmp_path: Path) -> None:
    cv = _read(live, live.prediction("cv"))
    rng = np.random.default_rng(18)
    noisy = tmp_path / "cv-noisy.npz"  # cv plus 1 mm of noise: the same method for every purpose
    write_prediction(noisy, replace(cv, joints=cv.joints + rng.normal(0, 1e-3, cv.joints.shape).astype(np.float32),
                                    metadata={**cv.metadata, "method": "cv noisy"}))  # fmt: skip
    truth = live.phase_set("open").truth
    shifted = tmp_path / "shifted.npz"  # the truth moved 1 cm along every axis: 14 mm of path error everywhere
    assert np.array_equal(cv.window_ids, truth.index.window_ids())
    write_prediction(shifted, replace(cv, joints=truth.future + np.float32(0.01), samples=None, prob=None,
                                      metadata={**cv.metadata, "method": "truth shifted"}))  # fmt: skip
    noisy_id = _submit(live, "verdicts noisy", noisy)
    shifted_id = _submit(live, "verdicts shifted", shifted)
    board = _board(live)
    ids = [s for s, _ in board]
    with live.client() as c:
        rows = c.get("/api/v1/phases/open/board").json()["rows"]
    kinds = {r["submission"]: r["kind"] for r in rows}
    cv_id = next(r["submission"] for r in rows if r["method"] == "cv" and r["kind"] == "baseline")

    for sid, path in ((noisy_id, noisy), (shifted_id, shifted)):
        standings = _standings(live, sid)
        assert {kinds[o] for o, _, _ in standings} == {"reference", "baseline"}
        for other, verdict, text in standings:
            want = _expected(live, path, other)
            assert verdict == want["verdict"], (sid, other)
            assert text == f"{want['ci95'][0]:+.1f}, {want['ci95'][1]:+.1f}"
    # 14 mm against the 250 mm of the forecasts here: better than both, though the small test set's intervals are wide
    shifted_standings = _standings(live, shifted_id)
    assert [v for _, v, _ in shifted_standings] == ["better", "better"]
    if next(o for o, _, _ in _standings(live, noisy_id) if kinds[o] == "baseline") == cv_id:
        assert dict((o, v) for o, v, _ in _standings(live, noisy_id))[cv_id] == "not distinguishable"

    # cv and its noisy copy are one run of marked rows (other tests' copies of cv may sit between them); the
    # first row never carries the mark
    lo, hi = sorted((ids.index(noisy_id), ids.index(cv_id)))
    assert all(board[i][1] for i in range(lo + 1, hi + 1))
    assert not board[0][1]
    assert ids[0] == shifted_id and ids[1] in {o for o, _, _ in shifted_standings}  # so told apart from the row above
    assert not board[1][1]
    with live.client() as c:
        assert "not distinguishable from the row above" in c.get("/phases/open").text
