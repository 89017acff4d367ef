"""A phase's board: one row per visible scored submission, ranked on the primary column, sortable by any.

Every error is lower-is-better. A missing value (pose of a path-only file) is a dash and sorts last whichever
way a column is sorted; it never ranks first. Ranks follow the primary column (path error, mean over 3 s), then
the submission time; the order shown may follow another column.

The follow-ahead board (`followahead_board`) is the second board of a phase: a row per visible submission with
the DP + forecast planner's view figures on the file's forecasts, ranked on its Tracking time (higher is better),
between the two rows that do not depend on any file: the myopic controller (the lower bound) and the DP planner
on the true future (the upper bound).
"""

import csv
import datetime as dt
import io
import threading
from dataclasses import dataclass
from enum import StrEnum, unique
from functools import cache
from http import HTTPStatus
from typing import Any, Final

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from realim.benchmark.protocol import load_protocol
from realim.leaderboard.intake import Refused
from realim.leaderboard.models import Phase, Result, Submission, Team

__all__ = [
    "FOLLOWAHEAD_COLUMNS",
    "FOLLOWAHEAD_PRIMARY",
    "BoardCache",
    "Column",
    "FollowAheadBoard",
    "Row",
    "Subset",
    "board_csv",
    "board_rows",
    "columns",
    "followahead_board",
    "followahead_phase",
    "primary_column",
]


@unique
class Subset(StrEnum):
    """Which windows a board shows: the public half, the private half, or all of them (admins)."""

    PUBLIC = "public"
    PRIVATE = "private"
    ALL = "all"


@dataclass(frozen=True)
class Column:
    """A board column.

    Attributes:
        key: its name in URLs, JSON and CSV ("path_mm.3.0s", "final_displacement_mm").
        group: the header's first row ("path (mm)", "pose (mm)", "").
        label: the header's second row.
        primary: the ranking column.
    """

    key: str
    group: str
    label: str
    primary: bool = False


@cache
def columns(protocol: str) -> tuple[Column, ...]:
    """The columns of a phase's board, from its protocol's horizons and means."""
    labels = load_protocol(protocol).labels
    primary = "mean3s" if "mean3s" in labels else labels[-1]
    out = [Column(f"path_mm.{lab}", "path (mm)", lab, primary=lab == primary) for lab in labels]
    out += [Column(f"pose_mm.{lab}", "pose (mm)", lab) for lab in labels]
    out += [Column("final_displacement_mm", "", "final (mm)"), Column("collision_rate", "", "collision")]
    return tuple(out)


def primary_column(protocol: str) -> Column:
    """The ranking column."""
    return next(c for c in columns(protocol) if c.primary)


@dataclass(frozen=True)
class Row:
    """A board row."""

    rank: int
    submission_id: int
    team: str
    method: str
    kind: str
    parameters: int
    uses_map: bool
    external_data: bool
    created_at: dt.datetime
    values: dict[str, float | None]

    def as_json(self) -> dict[str, Any]:
        """As the JSON board holds it."""
        return {
            "rank": self.rank, "submission": self.submission_id, "team": self.team, "method": self.method,
            "kind": self.kind, "parameters": self.parameters, "uses_map": self.uses_map,
            "external_data": self.external_data, "created_at": self.created_at.isoformat(), "values": self.values,
        }  # fmt: skip


def _values(summary: dict[str, Any], cols: tuple[Column, ...]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for c in cols:
        group, _, label = c.key.partition(".")
        v = summary.get(group)
        out[c.key] = (v or {}).get(label) if label else v
    return out


def _order(rows: list[Row], key: str, descending: bool) -> list[Row]:
    present = [r for r in rows if r.values.get(key) is not None]
    missing = [r for r in rows if r.values.get(key) is None]
    present.sort(key=lambda r: (r.values[key], r.rank), reverse=descending)
    return present + sorted(missing, key=lambda r: r.rank)


def _version(session: Session, phase: Phase) -> tuple[Any, ...]:
    """What changes whenever a phase's board does (a new result, which always has the highest id; a hidden
    flag), in one indexed query."""
    hidden = func.sum(case((Submission.hidden.is_(True), 1), else_=0))
    return tuple(session.execute(
        select(func.count(Submission.result_id), func.max(Submission.result_id), hidden)
        .where(Submission.phase_id == phase.id)
    ).one())  # fmt: skip


def _ranked(session: Session, phase: Phase, subset: Subset) -> list[Row]:
    cols = columns(phase.protocol)
    query = (
        select(Submission.id, Team.name, Submission.method, Submission.kind, Submission.parameters,
               Submission.uses_map, Submission.external_data, Submission.created_at, Result.summary)
        .join(Team, Team.id == Submission.team_id)
        .join(Result, Result.id == Submission.result_id)
        .where(Submission.phase_id == phase.id, Submission.hidden.is_(False))
    )  # fmt: skip
    primary = primary_column(phase.protocol).key
    raw = []
    for sid, team, method, kind, params, uses_map, external, created, summary in session.execute(query):
        part = summary.get(subset.value)
        if part is None:
            continue
        raw.append((sid, team, method, kind, params, uses_map, external, created, _values(part, cols)))
    raw.sort(key=lambda r: (r[8][primary] is None, r[8][primary] or 0.0, r[7], r[0]))
    return [Row(rank=i + 1, submission_id=r[0], team=r[1], method=r[2], kind=r[3], parameters=r[4], uses_map=r[5],
                external_data=r[6], created_at=r[7], values=r[8]) for i, r in enumerate(raw)]  # fmt: skip


class BoardCache:
    """Each board's ranked rows, rebuilt only when its phase changed (checked with one query per read), so a
    board of 10,000 submissions is read from memory between scorings. Safe across threads."""

    def __init__(self) -> None:
        self._boards: dict[tuple[int, Subset, bool], tuple[tuple[Any, ...], Any]] = {}
        self._lock = threading.Lock()

    def _get(self, session: Session, phase: Phase, subset: Subset, followahead: bool) -> Any:
        version = _version(session, phase)
        key = (phase.id, subset, followahead)
        with self._lock:
            cached = self._boards.get(key)
        if cached is not None and cached[0] == version:
            return cached[1]
        board = _followahead_ranked(session, phase, subset) if followahead else _ranked(session, phase, subset)
        with self._lock:
            self._boards[key] = (version, board)
        return board

    def rows(self, session: Session, phase: Phase, subset: Subset) -> list[Row]:
        """The board's rows in rank order (a shared list: do not change it)."""
        rows: list[Row] = self._get(session, phase, subset, followahead=False)
        return rows

    def followahead(self, session: Session, phase: Phase, subset: Subset) -> "FollowAheadBoard":
        """The phase's follow-ahead board (shared: do not change it)."""
        board: FollowAheadBoard = self._get(session, phase, subset, followahead=True)
        return board


def board_rows(
    session: Session,
    phase: Phase,
    subset: Subset,
    *,
    sort: str | None = None,
    descending: bool = False,
    cache: BoardCache | None = None,
) -> list[Row]:
    """The board of a phase.

    Args:
        session: a database session.
        phase: the phase.
        subset: which half's figures.
        sort: a column key to order by (default: the rank).
        descending: reverse that column's order (missing values stay last).
        cache: reuse the rows of an unchanged board.

    Raises:
        KeyError: `sort` names no column.
    """
    if sort is not None and sort not in {c.key for c in columns(phase.protocol)}:
        raise KeyError(sort)
    rows = cache.rows(session, phase, subset) if cache is not None else _ranked(session, phase, subset)
    return list(rows) if sort is None else _order(rows, sort, descending)


def board_csv(rows: list[Row], cols: tuple[Column, ...]) -> str:
    """The board as CSV: one row per submission, a column per figure (empty where missing)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    head = ["rank", "submission", "team", "method", "kind", "parameters", "uses_map", "external_data", "created_at"]
    writer.writerow([*head, *(c.key for c in cols)])
    for r in rows:
        fixed = [r.rank, r.submission_id, r.team, r.method, r.kind, r.parameters, int(r.uses_map),
                 int(r.external_data), r.created_at.isoformat()]  # fmt: skip
        writer.writerow([*fixed, *("" if r.values[c.key] is None else repr(r.values[c.key]) for c in cols)])
    return buf.getvalue()


# the follow-ahead figures of a controller, with the way each is better
FOLLOWAHEAD_COLUMNS: Final = (
    Column("area", "", "Area ↑"),
    Column("tracking_time", "", "Tracking time ↑", primary=True),
    Column("distance", "", "Distance ↓"),
)
FOLLOWAHEAD_PRIMARY: Final = "tracking_time"


@dataclass(frozen=True)
class FollowAheadBoard:
    """A phase's follow-ahead board.

    Attributes:
        rows: the submissions, ranked on the DP + forecast Tracking time (higher first), then the submission
            time; `values` hold that planner's area, tracking_time, distance (None if never detected), frames.
        bounds: {"myopic": figures, "dp_truth": figures}, the rows no forecast changes (from the newest
            result; None before any submission is scored).
        frames: the frames scored per controller (every row has the same), 0 before any.
        windows: "every" (the stride-1 windows, in runs) or "served" (each served window alone), "" before any.
    """

    rows: list[Row]
    bounds: dict[str, dict[str, Any]] | None
    frames: int
    windows: str

    def as_json(self) -> dict[str, Any]:
        """As the JSON board holds it (the phase and subset added by the route)."""
        return {"frames": self.frames, "windows": self.windows, "bounds": self.bounds,
                "rows": [r.as_json() for r in self.rows]}  # fmt: skip


def _followahead_ranked(session: Session, phase: Phase, subset: Subset) -> FollowAheadBoard:
    # only the small parts of the column (its JSON paths): the records stay in the database
    query = (
        select(Submission.id, Team.name, Submission.method, Submission.kind, Submission.parameters,
               Submission.uses_map, Submission.external_data, Submission.created_at, Result.id,
               Result.followahead["summary"][subset.value], Result.followahead["windows"])
        .join(Team, Team.id == Submission.team_id)
        .join(Result, Result.id == Submission.result_id)
        .where(Submission.phase_id == phase.id, Submission.hidden.is_(False))
    )  # fmt: skip
    found = [r for r in session.execute(query) if r[9] is not None]  # None: no board then, or no such half
    found.sort(key=lambda r: (-r[9]["dp_forecast"][FOLLOWAHEAD_PRIMARY], r[7], r[0]))
    rows = [Row(rank=i + 1, submission_id=r[0], team=r[1], method=r[2], kind=r[3], parameters=r[4], uses_map=r[5],
                external_data=r[6], created_at=r[7], values=dict(r[9]["dp_forecast"]))
            for i, r in enumerate(found)]  # fmt: skip
    if not found:
        return FollowAheadBoard(rows=rows, bounds=None, frames=0, windows="")
    newest = max(found, key=lambda r: r[8])
    part = newest[9]
    return FollowAheadBoard(rows=rows, bounds={c: part[c] for c in ("myopic", "dp_truth")},
                            frames=int(part["dp_truth"]["frames"]), windows=str(newest[10]))  # fmt: skip


def followahead_phase(phase: Phase) -> Phase:
    """The phase, if it has a follow-ahead board.

    Raises:
        Refused: 404, its site.yaml switched the board off.
    """
    if not phase.followahead:
        msg = f"phase '{phase.name}' has no follow-ahead board (its site.yaml sets followahead: false)"
        raise Refused(HTTPStatus.NOT_FOUND, msg)
    return phase


def followahead_board(
    session: Session, phase: Phase, subset: Subset, *, cache: BoardCache | None = None
) -> FollowAheadBoard:
    """The follow-ahead board of a phase (whose `followahead` switch is on)."""
    return (
        cache.followahead(session, phase, subset) if cache is not None else _followahead_ranked(session, phase, subset)
    )
