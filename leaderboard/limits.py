"""Per-team, per-phase limits: a rolling 24-hour count, a total, and submissions in flight.

What counts: queued, running and scored submissions, and failed ones when the phase says so. Refused uploads
never become rows, and system errors and cancelled submissions never count. Hosted submissions (baselines,
reference) are exempt. `check` runs inside the transaction that inserts the submission, under the write lock.
"""

import datetime as dt
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from realim.leaderboard.models import Phase, State, Submission

__all__ = ["DAY", "Quota", "counted_states", "quota"]

DAY = dt.timedelta(hours=24)


@dataclass(frozen=True)
class Quota:
    """A team's standing in a phase.

    Attributes:
        per_day_left: submissions left in the current rolling 24 hours.
        total_left: submissions left in the phase.
        in_flight: submissions queued or running now.
        in_flight_left: how many more may be in flight.
        next_slot_at: when the next submission is allowed, if none is now (None: now, or never for the total).
        reason: why none is allowed now ("" when one is).
    """

    per_day_left: int
    total_left: int
    in_flight: int
    in_flight_left: int
    next_slot_at: dt.datetime | None
    reason: str

    @property
    def remaining(self) -> int:
        """How many submissions may be made now, one after the other."""
        return max(0, min(self.per_day_left, self.total_left, self.in_flight_left))

    def as_json(self) -> dict[str, Any]:
        """The quota as the API returns it."""
        return {
            "remaining": self.remaining, "per_day_left": self.per_day_left, "total_left": self.total_left,
            "in_flight": self.in_flight, "in_flight_left": self.in_flight_left,
            "next_slot_at": self.next_slot_at.isoformat() if self.next_slot_at else None, "reason": self.reason,
        }  # fmt: skip


def counted_states(phase: Phase) -> tuple[str, ...]:
    """The states that cost quota in a phase."""
    states = [State.QUEUED, State.RUNNING, State.SCORED]
    if phase.count_failed:
        states.append(State.FAILED)
    return tuple(s.value for s in states)


def quota(session: Session, phase: Phase, team_id: int, now: dt.datetime) -> Quota:
    """A team's quota in a phase at `now`."""
    mine = (Submission.phase_id == phase.id, Submission.team_id == team_id)
    counted = Submission.state.in_(counted_states(phase))
    total = session.scalar(select(func.count()).where(*mine, counted)) or 0
    day_stamps = list(session.scalars(
        select(Submission.created_at).where(*mine, counted, Submission.created_at > now - DAY)
        .order_by(Submission.created_at)
    ))  # fmt: skip
    flying = (
        session.scalar(
            select(func.count()).where(*mine, Submission.state.in_((State.QUEUED.value, State.RUNNING.value)))
        )
        or 0
    )
    per_day_left = phase.per_day - len(day_stamps)
    total_left = phase.total - total
    in_flight_left = phase.in_flight - flying
    reason, next_slot = "", None
    if total_left <= 0:
        reason = f"the phase allows {phase.total} submissions per team and {total} were made"
    elif per_day_left <= 0:
        next_slot = day_stamps[len(day_stamps) - phase.per_day] + DAY
        reason = f"{phase.per_day} submissions per 24 hours; the next slot opens at {next_slot:%Y-%m-%d %H:%M:%S} UTC"
    elif in_flight_left <= 0:
        reason = f"{flying} submissions are still queued or running (at most {phase.in_flight}); wait for one"
    return Quota(per_day_left=max(0, per_day_left), total_left=max(0, total_left), in_flight=flying,
                 in_flight_left=max(0, in_flight_left), next_slot_at=next_slot, reason=reason)  # fmt: skip
