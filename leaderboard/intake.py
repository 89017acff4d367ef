"""Accepting a submission: validation, the quota check and the insert, the same for participants and hosts.

The file is validated before anything is written: first its archive's directory and each array's header
(`check_archive`: what a hostile file would make numpy allocate, before numpy reads it), then its content as
`realim score` validates it. The quota check, the idempotency and duplicate checks, the move into the store and
the insert then happen in one write-locked transaction, so concurrent uploads cannot pass a limit together, and
a refusal leaves no row, no stored file and no quota spent.
"""

import datetime as dt
import math
import zipfile
from dataclasses import dataclass
from http import HTTPStatus
from pathlib import Path
from typing import Final

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from realim.errors import SubmissionError
from realim.leaderboard.db import Database
from realim.leaderboard.limits import Quota, quota
from realim.leaderboard.models import Kind, Phase, State, Submission, Team, utcnow
from realim.leaderboard.phaseset import PhaseSet
from realim.leaderboard.queue import event
from realim.leaderboard.scoring import validate_upload
from realim.leaderboard.store import Incoming, Store

__all__ = ["MAX_MEMBERS", "Accepted", "Refused", "accept", "check_archive", "check_open", "check_quota"]

MAX_MEMBERS: Final = 16  # a prediction file holds at most five arrays (prediction.KNOWN_ARRAYS)
_COMPRESSIONS: Final = frozenset({zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED})  # what numpy.savez[_compressed] writes


class Refused(Exception):  # noqa: N818 (an answer to the client, not a server fault)
    """An upload or request refused: the HTTP status and the one-line reason the client is shown."""

    def __init__(self, status: HTTPStatus, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass(frozen=True)
class Accepted:
    """An accepted submission: its id, the team's quota after it, and whether it replayed an earlier upload."""

    submission_id: int
    quota: Quota
    replayed: bool


def check_open(phase: Phase, now: dt.datetime) -> None:
    """Refuse uploads outside the phase's dates.

    Raises:
        Refused: 403, the phase has not opened or has closed.
    """
    if now < phase.opens_at:
        raise Refused(HTTPStatus.FORBIDDEN, f"phase '{phase.name}' opens at {phase.opens_at:%Y-%m-%d %H:%M} UTC")
    if phase.closes_at is not None and now >= phase.closes_at:
        msg = f"phase '{phase.name}' closed at {phase.closes_at:%Y-%m-%d %H:%M} UTC; it takes no more submissions"
        raise Refused(HTTPStatus.FORBIDDEN, msg)


def check_quota(q: Quota) -> None:
    """Refuse when no submission is allowed now.

    Raises:
        Refused: 429 with the reason (and when the next slot opens).
    """
    if q.remaining <= 0:
        raise Refused(HTTPStatus.TOO_MANY_REQUESTS, f"over the limit: {q.reason}")


def _check_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, shown_as: str) -> None:
    """Refuse a member that is not a plain .npy array whose header matches its size.

    Only the member's first bytes are inflated (the .npy header): an absurd shape is refused before numpy would
    allocate it, an object dtype before anything could be unpickled.

    Raises:
        SubmissionError: one line naming the member.
    """
    where = f"{shown_as}: member '{info.filename[:80]}'"
    if not info.filename.endswith(".npy") or "/" in info.filename:
        msg = f"{where} is not a .npy array; a prediction file holds only arrays (numpy.savez)"
        raise SubmissionError(msg)
    if info.flag_bits & 0x1 or info.compress_type not in _COMPRESSIONS:
        msg = f"{where} is encrypted or uses zip compression {info.compress_type}; save it with numpy.savez"
        raise SubmissionError(msg)
    try:
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)  # 2.0 and 3.0 share the layout of the header's length
            fmt = np.lib.format
            shape, _fortran, dtype = (fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0)(f)
            header_bytes = f.tell()
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        msg = f"{where} is not a readable .npy array ({str(err)[:120]}); save it with numpy.savez"
        raise SubmissionError(msg) from err
    if dtype.hasobject:
        msg = f"{where} holds Python objects (a pickle), which realim never loads; save plain arrays"
        raise SubmissionError(msg)
    data_bytes = math.prod(shape) * dtype.itemsize  # Python ints: no overflow for absurd shapes
    if data_bytes != info.file_size - header_bytes:
        msg = (f"{where} declares {dtype} {shape} ({data_bytes} bytes) but holds {info.file_size - header_bytes} "
               f"bytes of data; write the file with numpy.savez")  # fmt: skip
        raise SubmissionError(msg)


def check_archive(path: Path, max_bytes: int, shown_as: str = "upload") -> None:
    """Refuse a hostile .npz from its zip directory and array headers, before any array is read.

    A zip bomb (members that inflate past `max_bytes`), too many members, a member that is not .npy, an object
    (pickled) array, or a header whose shape does not match the member's size is refused here; reading a member
    later inflates at most its declared size (zipfile stops there), so memory stays bounded by `max_bytes`. A
    file that is not a zip archive at all is left to the validator, which names it.

    Raises:
        SubmissionError: one line naming `shown_as` and the member.
    """
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError):
        return  # not an archive: read_prediction says so in its own words
    with zf:
        members = zf.infolist()
        if len(members) > MAX_MEMBERS:
            msg = f"{shown_as}: {len(members)} members in the archive (a prediction file holds at most five arrays)"
            raise SubmissionError(msg)
        unpacked = sum(info.file_size for info in members)
        if unpacked > max_bytes:
            msg = (f"{shown_as}: its arrays unpack to {unpacked / 2**20:.0f} MiB, over the "
                   f"{max_bytes / 2**20:.0f} MiB cap; submit the forecasts of the phase's windows only")  # fmt: skip
            raise SubmissionError(msg)
        for info in members:
            _check_member(zf, info, shown_as)


def _replay(session: Session, team_id: int, phase: Phase, incoming: Incoming, key: str) -> int | None:
    """The submission an Idempotency-Key was first used for, if any.

    Raises:
        Refused: 409, the key was used for another file or phase.
    """
    first = session.scalar(select(Submission).where(Submission.team_id == team_id, Submission.idempotency_key == key))
    if first is None:
        return None
    if first.sha256 != incoming.sha256 or first.phase_id != phase.id:
        msg = f"Idempotency-Key '{key}' was used for submission {first.id} with other content; use a new key"
        raise Refused(HTTPStatus.CONFLICT, msg)
    return first.id


def _refuse_twin(session: Session, team_id: int, phase: Phase, incoming: Incoming) -> None:
    """Refuse a file the team already submitted to the phase (unless that one was cancelled or hit an error).

    Raises:
        Refused: 409.
    """
    twin = session.scalar(select(Submission.id).where(
        Submission.team_id == team_id, Submission.phase_id == phase.id, Submission.sha256 == incoming.sha256,
        Submission.state.notin_((State.CANCELLED.value, State.ERROR.value))))  # fmt: skip
    if twin is not None:
        msg = f"this file (sha256 {incoming.sha256[:12]}) was already submitted as {twin}; nothing was charged"
        raise Refused(HTTPStatus.CONFLICT, msg)


def accept(
    db: Database,
    store: Store,
    phase: Phase,
    phase_set: PhaseSet,
    team_id: int,
    incoming: Incoming,
    *,
    kind: Kind = Kind.PARTICIPANT,
    idempotency_key: str | None = None,
) -> Accepted:
    """Validate a received file and, if it passes, store it and queue its scoring.

    Raises:
        Refused: 422 invalid file (`check_archive`'s or the validator's line), 409 a duplicate or a reused
            Idempotency-Key, 403 phase not open, 429 over a limit.
    """
    try:
        check_archive(incoming.path, max_bytes=phase.max_upload_mb << 20)
        pred = validate_upload(incoming.path, phase_set, max_bytes=phase.max_upload_mb << 20)
    except SubmissionError as err:
        raise Refused(HTTPStatus.UNPROCESSABLE_ENTITY, str(err)) from err
    meta = pred.metadata
    hosted = kind is not Kind.PARTICIPANT
    kept_new = False
    try:
        with db.write_session() as session:
            now = utcnow()
            session.execute(select(Team.id).where(Team.id == team_id).with_for_update())  # PostgreSQL: per-team lock
            if idempotency_key is not None and (first := _replay(session, team_id, phase, incoming, idempotency_key)):
                return Accepted(first, quota(session, phase, team_id, now), replayed=True)
            if not hosted:  # the site's own baselines may be added to a phase at any time
                check_open(phase, now)
            _refuse_twin(session, team_id, phase, incoming)
            if not hosted:
                check_quota(quota(session, phase, team_id, now))
            sub = Submission(
                phase_id=phase.id, team_id=team_id, kind=kind.value, sha256=incoming.sha256,
                size_bytes=incoming.size_bytes, method=str(meta.get("method", ""))[:256],
                description=str(meta.get("description", "")), parameters=int(meta.get("parameters", 0)),
                uses_map=bool(meta["inputs"]["map"]), uses_cloud=bool(meta["inputs"]["cloud"]),
                external_data=bool(meta["inputs"]["external_data"]), file_metadata=meta,
                idempotency_key=idempotency_key, state=State.QUEUED.value, message="", hidden=False,
                priority=0 if hosted else 1, attempts=0, created_at=now, updated_at=now,
            )  # fmt: skip
            session.add(sub)
            session.flush()
            event(session, sub.id, State.QUEUED, f"received {incoming.size_bytes} bytes, sha256 {incoming.sha256}")
            _, kept_new = store.keep(incoming)  # under the write lock: no other transaction decides meanwhile
            session.flush()
            left = quota(session, phase, team_id, now)
            return Accepted(sub.id, left, replayed=False)
    except BaseException:
        if kept_new:
            store.forget(incoming.sha256)
        raise
