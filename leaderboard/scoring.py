"""Scoring a stored submission: `realim score`'s record for the whole set, then for each half.

The whole set's record is `realim.benchmark.score.score_prediction` of the file validated by
`read_prediction`, exactly what `realim score --json` writes for it; each half is the same function on the
half's windows. The board reads a small summary of each.

The follow-ahead board's figures are `realim.followahead.task.score_followahead` of the same file on the same
windows (what `realim followahead --json` writes for a phase that is not hidden), pooled per half from the
record's sequences.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from realim import __version__
from realim.benchmark.compare import WindowErrors
from realim.benchmark.hidden import Half, score_halves
from realim.benchmark.prediction import Prediction, read_prediction
from realim.benchmark.score import ScoreRecord, score_prediction
from realim.errors import SubmissionError
from realim.followahead.table import CONTROLLERS, FollowAheadRecord, pool
from realim.followahead.task import score_followahead
from realim.leaderboard.models import Phase, Result
from realim.leaderboard.phaseset import PhaseSet, load_phase_set
from realim.leaderboard.verdicts import half_errors

__all__ = ["SUMMARY_KEYS", "Scored", "Scorer", "followahead_result", "summary", "validate_upload"]

SUMMARY_KEYS = ("path_mm", "pose_mm", "final_displacement_mm", "collision_rate", "windows")


def summary(record: ScoreRecord) -> dict[str, Any]:
    """The board's columns of a score record."""
    out: dict[str, Any] = {k: record[k] for k in SUMMARY_KEYS}  # type: ignore[literal-required]
    out["collision_rate"] = record["collision_rate"]["prediction"]
    return out


def validate_upload(path: Path, phase_set: PhaseSet, max_bytes: int, shown_as: str = "upload") -> Prediction:
    """Validate an uploaded file against a phase as `realim score` would, and refuse oracle files.

    Args:
        path: the file.
        phase_set: the phase's scored set.
        max_bytes: the phase's size cap.
        shown_as: the name used in messages instead of the server-side path.

    Raises:
        SubmissionError: the first problem, one line naming `shown_as`.
    """
    try:
        pred = read_prediction(path, protocol=phase_set.protocol, expected_ids=phase_set.window_ids,
                               split=phase_set.split, set_name=phase_set.set_name, max_bytes=max_bytes)  # fmt: skip
    except SubmissionError as err:
        raise SubmissionError(str(err).replace(str(path), shown_as)) from err
    if pred.metadata.get("oracle"):
        msg = f"{shown_as}: metadata marks it an oracle file (ground-truth futures); the benchmark refuses those"
        raise SubmissionError(msg)
    return pred


def followahead_result(record: FollowAheadRecord, phase_set: PhaseSet) -> dict[str, Any]:
    """What a result keeps of a follow-ahead record: which windows were driven ("every" or "served"), the three
    controllers' figures over the whole set and each half (the public half is the whole set when the phase has no
    private half), and the record."""
    seqs = record["per_sequence"]

    def over(ids: tuple[str, ...]) -> dict[str, Any]:
        return {c: pool([seqs[s][c] for s in ids if s in seqs]) for c in CONTROLLERS}  # type: ignore[literal-required]

    halves = phase_set.halves
    out = {"all": dict(record["overall"])}
    if halves is None:
        out["public"] = out["all"]
    else:
        out |= {"public": over(halves.public), "private": over(halves.private)}
    return {"windows": record["settings"]["windows"], "summary": out, "record": dict(record)}


@dataclass(frozen=True)
class Scored:
    """A scored file: its result, and its per-window errors on each half (what paired verdicts compare)."""

    result: Result
    errors: dict[Half, WindowErrors]


@dataclass
class Scorer:
    """Scores submissions of any phase; each phase's truth is loaded once per process."""

    dataset: Path
    key: bytes
    _sets: dict[int, PhaseSet] = field(default_factory=dict)
    _bounds: dict[int, FollowAheadRecord] = field(default_factory=dict)

    def phase_set(self, phase: Phase) -> PhaseSet:
        """The phase's scored set (loaded on first use)."""
        if phase.id not in self._sets:
            self._sets[phase.id] = load_phase_set(phase, self.dataset, self.key)
        return self._sets[phase.id]

    def score(self, path: Path, phase: Phase) -> Scored:
        """Score a stored file of a phase (not yet bound to a submission): its result and per-window errors.

        Raises:
            SubmissionError: the file fails validation (possible after a protocol or dataset change).
        """
        ps = self.phase_set(phase)
        pred = validate_upload(path, ps, max_bytes=phase.max_upload_mb << 20, shown_as=path.name)
        record = score_prediction(pred, ps.truth, ps.protocol)
        public: ScoreRecord | None = record
        private: ScoreRecord | None = None
        if ps.halves is not None:
            halves = score_halves(pred, ps.truth, ps.protocol, ps.halves)
            public, private = halves[Half.PUBLIC], halves[Half.PRIVATE]
        if public is None:  # split_halves keeps both halves non-empty; this guards the invariant
            msg = f"phase '{phase.name}': its public half has no windows"
            raise RuntimeError(msg)
        summaries = {"all": summary(record), "public": summary(public)}
        if private is not None:
            summaries["private"] = summary(private)
        result = Result(record=dict(record), public=dict(public), private=None if private is None else dict(private),
                        summary=summaries, followahead=self.followahead(pred, phase),
                        protocol_sha256=ps.protocol.sha256, scorer_version=__version__, worker="")  # fmt: skip
        return Scored(result=result, errors=half_errors(pred, ps))

    def followahead(self, pred: Prediction, phase: Phase) -> dict[str, Any] | None:
        """The follow-ahead figures of a validated file of a phase (None when the phase has no such board).

        The myopic and ground-truth rows do not depend on the file: they are driven for the phase's first file
        in this process and copied for the next ones.

        Raises:
            SubmissionError: the file's metadata names another dataset.
        """
        if not phase.followahead:
            return None
        ps = self.phase_set(phase)
        record = score_followahead(pred, ps.dataset, ps.split, ps.set_name, ps.protocol,
                                   served=ps.truth.index if ps.hidden else None,
                                   bounds=self._bounds.get(phase.id))  # fmt: skip
        self._bounds.setdefault(phase.id, record)
        return followahead_result(record, ps)
