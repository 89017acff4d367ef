"""The follow-ahead board: the worker scores every file on the task, the board ranks DP + forecast between the
myopic and ground-truth bounds, on the phase's own windows (all stride-1 windows, or each served one alone)."""

import json
from importlib.resources import files
from pathlib import Path
from typing import Any, cast

import pytest
from alembic import command
from live_site import Live
from sqlalchemy import select, text

from realim.benchmark.hidden import Half, hidden_index
from realim.benchmark.prediction import read_prediction
from realim.benchmark.protocol import load_protocol
from realim.followahead.table import CONTROLLERS, FollowAheadRecord, pool
from realim.followahead.task import score_followahead, served_episodes
from realim.format.dataset import open_dataset
from realim.leaderboard.board import Subset, followahead_board
from realim.leaderboard.config import PhaseConfig, SiteError, site_config
from realim.leaderboard.db import Database, _alembic_config, head_revision, upgrade
from realim.leaderboard.models import Phase, Result, Submission, Team, utcnow
from realim.leaderboard.phaseset import check_phases
from realim.models.baselines import predict_baseline

PROTOCOL = load_protocol("realim-v1")


def board(live: Live, phase: str, subset: str = "public", token: str | None = None) -> dict[str, Any]:
    with live.client(token) as client:
        got = client.get(f"/api/v1/phases/{phase}/followahead", params={"subset": subset})
    assert got.status_code == 200, got.text
    body: dict[str, Any] = got.json()
    return body


def row_of(body: dict[str, Any], method: str) -> dict[str, Any]:
    return next(r for r in body["rows"] if r["method"] == method)


@pytest.fixture(scope="module")
def open_record(live: Live) -> dict[str, Any]:
    """The cv file of the `one` phase (every window of the val set) scored on the task independently."""
    ds = open_dataset(live.dataset)
    return dict(score_followahead(live.prediction("cv"), ds, live.split, "val", PROTOCOL))


def test_the_board_ranks_dp_forecast_on_tracking_time_between_the_bounds(
    live: Live, open_record: dict[str, Any]
) -> None:
    live.wait_idle()
    body = board(live, "one")
    assert body["primary_column"] == "tracking_time" and body["windows"] == "every"
    times = [r["values"]["tracking_time"] for r in body["rows"]]
    assert times == sorted(times, reverse=True) and [r["rank"] for r in body["rows"]] == list(range(1, len(times) + 1))
    assert {"cv", "kalman"} <= {r["method"] for r in body["rows"]}
    # the worker's figures are the task score of the same file, computed here independently
    assert row_of(body, "cv")["values"] == open_record["overall"]["dp_forecast"]
    assert body["bounds"] == {c: open_record["overall"][c] for c in ("myopic", "dp_truth")}
    assert body["frames"] == open_record["frames"]
    assert {c["key"]: c["higher_is_better"] for c in body["columns"]} == {
        "area": True, "tracking_time": True, "distance": False,
    }  # fmt: skip


def test_a_hidden_phase_drives_each_served_window_alone_per_half(live: Live) -> None:
    live.wait_idle()
    ps = live.phase_set("test")
    assert ps.halves is not None
    ds = open_dataset(live.dataset)
    served = hidden_index(ds, live.split, "test", PROTOCOL)
    pred = read_prediction(live.prediction("cv", "test"), protocol=PROTOCOL, expected_ids=served.window_ids())
    record = score_followahead(pred, ds, live.split, "test", PROTOCOL, served=served)
    assert record["settings"]["windows"] == "served"
    assert record["frames"] == len(served) * (PROTOCOL.future + 1)  # each window: its now to its last future frame
    assert record["episodes"] == len(served)
    body = board(live, "test")
    assert body["windows"] == "served"
    public = [s for s in ps.halves.of(Half.PUBLIC) if s in record["per_sequence"]]
    expected = pool([record["per_sequence"][s]["dp_forecast"] for s in public])
    assert row_of(body, "cv")["values"] == expected
    assert body["frames"] == sum(record["per_sequence"][s]["frames"] for s in public) < record["frames"]


def test_the_private_half_waits_for_the_close_and_is_shown_after(live: Live) -> None:
    with live.client() as client:
        refused = client.get("/api/v1/phases/test/followahead", params={"subset": "private"})
        assert refused.status_code == 403 and "after it closes" in refused.json()["detail"]
        missing = client.get("/api/v1/phases/nowhere/followahead")
        assert missing.status_code == 404
    live.wait_idle()
    assert board(live, "closed", "private")["rows"]
    assert board(live, "test", "private", token=live.admin)["rows"]


def test_the_pages_show_the_board_and_each_submissions_figures(live: Live, open_record: dict[str, Any]) -> None:
    live.wait_idle()
    body = board(live, "one")
    cv = row_of(body, "cv")
    with live.client() as client:
        page = client.get("/phases/one/followahead")
        sub = client.get(f"/submissions/{cv['submission']}")
        main = client.get("/phases/one")
    assert page.status_code == 200 and sub.status_code == 200
    html = page.text
    assert html.index("DP + ground truth (upper bound)") < html.index(">cv<") < html.index("myopic (EKF, lower bound)")
    assert f"{cv['values']['tracking_time']:.3f}" in html
    assert 'href="/phases/one/followahead?subset=public"' in main.text
    assert "Follow-ahead task" in sub.text
    for key in CONTROLLERS:
        assert f"{open_record['overall'][key]['tracking_time']:.3f}" in sub.text


def test_the_bounds_copied_from_an_earlier_record_give_the_same_record(live: Live, open_record: dict[str, Any]) -> None:
    ds = open_dataset(live.dataset)
    kalman = live.prediction("kalman")
    fresh = score_followahead(kalman, ds, live.split, "val", PROTOCOL)
    reused = score_followahead(kalman, ds, live.split, "val", PROTOCOL, bounds=cast(FollowAheadRecord, open_record))
    assert reused == fresh
    other = {**open_record, "settings": {**open_record["settings"], "episode_s": 5.0}}
    with pytest.raises(ValueError, match="other windows, settings"):
        score_followahead(kalman, ds, live.split, "val", PROTOCOL, bounds=cast(FollowAheadRecord, other))


def test_pooled_sequences_give_the_records_overall_figures(live: Live) -> None:
    ds = open_dataset(live.dataset)
    pred = predict_baseline("cv", ds, live.split, "test", PROTOCOL)  # every stride-1 window of two sequences
    record: dict[str, Any] = dict(score_followahead(pred, ds, live.split, "test", PROTOCOL))
    assert len(record["per_sequence"]) >= 2
    for key in CONTROLLERS:
        pooled = pool([seq[key] for seq in record["per_sequence"].values()])
        figures = record["overall"][key]
        assert pooled["frames"] == figures["frames"]
        for name in ("area", "tracking_time", "distance"):
            assert pooled[name] == pytest.approx(figures[name], abs=2e-4)


def test_served_episodes_run_from_each_windows_now_to_its_last_future_frame(live: Live) -> None:
    served = hidden_index(open_dataset(live.dataset), live.split, "test", PROTOCOL)
    episodes = served_episodes(served, 0)
    assert len(episodes) == served.starts[0].size
    for ep, start in zip(episodes, served.starts[0], strict=True):
        assert ep.frames[0] == start + PROTOCOL.history - 1 and ep.frames[-1] == start + PROTOCOL.window - 1
        assert (
            (ep.windows == ep.windows[0]).all()
            and ep.lags is not None
            and list(ep.lags) == list(range(PROTOCOL.future + 1))
        )


def test_a_phase_may_switch_the_board_off_and_must_for_a_stride_over_1(sim_dataset: Path, tmp_path: Path) -> None:
    doc = json.loads((files("realim.benchmark.protocols") / "realim-v1.json").read_text(encoding="utf-8"))
    strided = tmp_path / "strided.json"
    strided.write_text(json.dumps({**doc, "name": "strided", "stride": 2}))
    phase = PhaseConfig(name="val", set_name="val", protocol=str(strided), hidden=False, private_share=0.0)
    with pytest.raises(SiteError, match=r"^phase 'val': its follow-ahead board acts at every frame.*stride 2; set "
                                        r"'followahead: false' for phase 'val' in site.yaml$"):  # fmt: skip
        check_phases(site_config(sim_dataset, phases=(phase,)))
    off = PhaseConfig(name="val", set_name="val", protocol=str(strided), hidden=False, private_share=0.0,
                      followahead=False)  # fmt: skip
    check_phases(site_config(sim_dataset, phases=(off,)))


def _switch(live: Live, phase: str, on: bool) -> None:
    db = live.site.database()
    try:
        with db.write_session() as session:
            session.execute(text(f"UPDATE phases SET followahead = {'true' if on else 'false'} WHERE name = '{phase}'"))
    finally:
        db.dispose()


def test_the_switch_off_route_is_one_line(live: Live) -> None:
    _switch(live, "one", on=False)
    try:
        with live.client() as client:
            got = client.get("/api/v1/phases/one/followahead")
            page = client.get("/phases/one")
    finally:
        _switch(live, "one", on=True)
    assert got.status_code == 404
    assert got.json()["detail"] == "phase 'one' has no follow-ahead board (its site.yaml sets followahead: false)"
    assert "follow-ahead board" not in page.text


def test_migration_0002_keeps_existing_phases_with_the_board_on(database_url: str) -> None:
    db = Database(database_url)
    with db.engine.begin() as conn:
        command.upgrade(_alembic_config(conn), "0001")
    with db.engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO phases (name, split, set_name, protocol, opens_at, public, hidden, private_share, per_day, "
            "total, in_flight, count_failed, max_upload_mb) VALUES ('old', 'default', 'test', 'realim-v1', "
            "'2026-01-01 00:00:00', true, true, 0.5, 5, 100, 2, false, 256)"
        ))  # fmt: skip
    assert upgrade(db) == head_revision() == "0002"
    with db.engine.connect() as conn:
        assert conn.execute(text("SELECT followahead FROM phases WHERE name = 'old'")).scalar_one() in (True, 1)
        assert conn.execute(text("SELECT count(*) FROM results WHERE followahead IS NOT NULL")).scalar_one() == 0
    with db.engine.begin() as conn:  # and back down
        command.downgrade(_alembic_config(conn), "0001")
    db.dispose()


def test_results_without_follow_ahead_figures_are_not_on_its_board(database_url: str) -> None:
    db = Database(database_url)
    upgrade(db)
    figures = {"area": 0.1, "tracking_time": 0.5, "distance": 0.2, "frames": 16}
    summary = {"myopic": {**figures, "tracking_time": 0.25}, "dp_forecast": figures, "dp_truth": figures}
    with db.write_session() as session:
        phase = Phase(name="p", split="default", set_name="test", protocol="realim-v1", opens_at=utcnow(), public=True,
                      hidden=True, private_share=0.0, per_day=5, total=9, in_flight=2, count_failed=False,
                      max_upload_mb=1, followahead=True)  # fmt: skip
        team = Team(name="t")
        session.add_all([phase, team])
        session.flush()
        for k, fa in enumerate((None, {"windows": "served", "summary": {"all": summary, "public": summary}})):
            sub = Submission(phase_id=phase.id, team_id=team.id, kind="participant", sha256=f"{k:064d}", size_bytes=1,
                             method=f"m{k}", file_metadata={}, state="scored")  # fmt: skip
            session.add(sub)
            session.flush()
            result = Result(submission_id=sub.id, record={}, public={}, private=None, summary={}, followahead=fa,
                            protocol_sha256="", scorer_version="", worker="")  # fmt: skip
            session.add(result)
            session.flush()
            sub.result_id = result.id
    with db.session() as session:
        phase = session.scalars(select(Phase)).one()
        board = followahead_board(session, phase, Subset.PUBLIC)
        private = followahead_board(session, phase, Subset.PRIVATE)
    db.dispose()
    assert [r.method for r in board.rows] == ["m1"] and board.rows[0].values == figures
    assert board.bounds == {"myopic": summary["myopic"], "dp_truth": figures}
    assert board.windows == "served" and board.frames == 16
    assert private.rows == [] and private.bounds is None  # no private half: nothing to show
