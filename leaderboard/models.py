"""The site's database tables (SQLAlchemy 2 ORM), the same on SQLite and PostgreSQL.

A submission row is also its scoring job: its state, lease and heartbeat live on the row, so a state change, a
result and the quota it costs change in one transaction. Migrations under migrations/ create these tables;
tests/leaderboard/test_migrations.py checks the two agree.
"""

import datetime as dt
from enum import StrEnum, unique
from typing import Any

from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

__all__ = [
    "Base",
    "Event",
    "Kind",
    "Phase",
    "Result",
    "Scope",
    "State",
    "Submission",
    "Team",
    "Token",
    "UTCDateTime",
    "Worker",
    "utcnow",
]


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timezone-aware UTC time stored as such on PostgreSQL and as naive UTC on SQLite (which has no zones)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        """Aware times only, converted to UTC."""
        if value is None:
            return None
        if value.tzinfo is None:
            msg = "naive datetime given to the database; use an aware UTC time"
            raise ValueError(msg)
        value = value.astimezone(dt.UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        """Aware UTC times back."""
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


def utcnow() -> dt.datetime:
    """Now, aware, UTC."""
    return dt.datetime.now(dt.UTC)


@unique
class State(StrEnum):
    """A submission's state: queued -> running -> scored | failed | error; cancelled from queued or running.

    `failed` is the file's fault (its message is shown; never retried); `error` is the system's (retried a few
    times first; never costs quota).
    """

    QUEUED = "queued"
    RUNNING = "running"
    SCORED = "scored"
    FAILED = "failed"
    ERROR = "error"
    CANCELLED = "cancelled"


@unique
class Kind(StrEnum):
    """Who made a submission: a participant, or the site itself (a hosted baseline or the reference model)."""

    PARTICIPANT = "participant"
    BASELINE = "baseline"
    REFERENCE = "reference"


@unique
class Scope(StrEnum):
    """What a token may do."""

    PARTICIPANT = "participant"
    ADMIN = "admin"


class Base(DeclarativeBase):
    """Base of every table."""

    type_annotation_map: dict[Any, Any] = {dt.datetime: UTCDateTime(), dict[str, Any]: JSON()}  # noqa: RUF012


class Phase(Base):
    """A phase: a set of a split, scored under a protocol, open between two dates."""

    __tablename__ = "phases"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    split: Mapped[str] = mapped_column(String(512))
    set_name: Mapped[str] = mapped_column(String(64))
    protocol: Mapped[str] = mapped_column(String(512))
    opens_at: Mapped[dt.datetime]
    closes_at: Mapped[dt.datetime | None]
    public: Mapped[bool] = mapped_column(Boolean)
    hidden: Mapped[bool] = mapped_column(Boolean)
    private_share: Mapped[float] = mapped_column(Float)
    per_day: Mapped[int] = mapped_column(Integer)
    total: Mapped[int] = mapped_column(Integer)
    in_flight: Mapped[int] = mapped_column(Integer)
    count_failed: Mapped[bool] = mapped_column(Boolean)
    max_upload_mb: Mapped[int] = mapped_column(Integer)
    followahead: Mapped[bool] = mapped_column(Boolean, default=True)  # the follow-ahead board (migration 0002)

    def is_open(self, now: dt.datetime) -> bool:
        """Whether uploads are accepted at `now`."""
        return self.opens_at <= now and (self.closes_at is None or now < self.closes_at)

    def is_closed(self, now: dt.datetime) -> bool:
        """Whether the phase has ended (its private half is then public)."""
        return self.closes_at is not None and now >= self.closes_at


class Team(Base):
    """A team (the site's own hosted submissions belong to a team of kind `hosted`)."""

    __tablename__ = "teams"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)
    hosted: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Token(Base):
    """A token: its public id and the keyed hash of its secret, never the secret itself."""

    __tablename__ = "tokens"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id"))
    scope: Mapped[str] = mapped_column(String(16))
    secret_hash: Mapped[str] = mapped_column(String(64))
    label: Mapped[str] = mapped_column(String(128), default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[dt.datetime | None]
    last_used_at: Mapped[dt.datetime | None]


class Submission(Base):
    """A submitted prediction file and its scoring job."""

    __tablename__ = "submissions"
    __table_args__ = (
        UniqueConstraint("team_id", "idempotency_key", name="uq_submissions_team_idempotency"),
        Index("ix_submissions_queue", "state", "priority", "id"),
        Index("ix_submissions_team_phase", "team_id", "phase_id", "created_at"),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    phase_id: Mapped[int] = mapped_column(ForeignKey("phases.id"))
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id"))
    kind: Mapped[str] = mapped_column(String(16))
    sha256: Mapped[str] = mapped_column(String(64))
    size_bytes: Mapped[int] = mapped_column(Integer)
    method: Mapped[str] = mapped_column(String(256))
    description: Mapped[str] = mapped_column(Text, default="")
    parameters: Mapped[int] = mapped_column(Integer, default=0)
    uses_map: Mapped[bool] = mapped_column(Boolean, default=False)
    uses_cloud: Mapped[bool] = mapped_column(Boolean, default=False)
    external_data: Mapped[bool] = mapped_column(Boolean, default=False)
    file_metadata: Mapped[dict[str, Any]]
    idempotency_key: Mapped[str | None] = mapped_column(String(128))
    state: Mapped[str] = mapped_column(String(16))
    message: Mapped[str] = mapped_column(Text, default="")
    hidden: Mapped[bool] = mapped_column(Boolean, default=False)
    priority: Mapped[int] = mapped_column(Integer, default=1)  # lower first: hosted submissions are 0
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    lease_id: Mapped[str | None] = mapped_column(String(32))
    lease_owner: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[dt.datetime | None]
    result_id: Mapped[int | None] = mapped_column(Integer)  # the current result (no FK: results point back)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Result(Base):
    """One scoring of a submission: the record `realim score --json` prints, and its two halves.

    Attributes:
        record: the whole scored set's record, exactly as realim.benchmark.score returns it.
        public: the public half's record (the whole set's when the phase has no private half).
        private: the private half's record, or None.
        summary: the board's columns per subset: {"all"|"public"|"private": {"path_mm": .., "pose_mm": ..,
            "final_displacement_mm": .., "collision_rate": ..}}, small, so a board of 10,000 rows reads fast.
        followahead: the follow-ahead task's figures (realim.leaderboard.scoring.followahead_result): {"windows":
            "every"|"served", "summary": {"all"|"public"|"private": {"myopic"|"dp_forecast"|"dp_truth": {"area",
            "tracking_time", "distance", "frames"}}}, "record": the whole set's record}; None when the phase has
            no follow-ahead board or the result was scored before migration 0002.
    """

    __tablename__ = "results"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    submission_id: Mapped[int] = mapped_column(ForeignKey("submissions.id"), index=True)
    record: Mapped[dict[str, Any]]
    public: Mapped[dict[str, Any]]
    private: Mapped[dict[str, Any] | None]
    summary: Mapped[dict[str, Any]]
    followahead: Mapped[dict[str, Any] | None]
    protocol_sha256: Mapped[str] = mapped_column(String(64))
    scorer_version: Mapped[str] = mapped_column(String(32))
    worker: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Event(Base):
    """A submission's state history (the submission page shows it)."""

    __tablename__ = "events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    submission_id: Mapped[int] = mapped_column(ForeignKey("submissions.id"), index=True)
    state: Mapped[str] = mapped_column(String(16))
    message: Mapped[str] = mapped_column(Text, default="")
    worker: Mapped[str] = mapped_column(String(64), default="")
    at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Worker(Base):
    """A scoring worker, as it last reported itself."""

    __tablename__ = "workers"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    host: Mapped[str] = mapped_column(String(256))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    seen_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    job_id: Mapped[int | None] = mapped_column(Integer)
    scored: Mapped[int] = mapped_column(Integer, default=0)
