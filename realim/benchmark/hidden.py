"""Hidden-test phases: which windows are scored and served, the public and private halves, the served inputs.

A hidden phase keeps the futures of its scored windows on the server and serves only their inputs. With the
stride-1 windows of a protocol, the history of a window 15 frames later holds an earlier window's whole future,
so a hidden phase scores and serves only windows chosen by the protocol's `hidden` rule: in time order, a window
is kept when the first source sample its history depends on lies more than `guard_s` after the last source
sample of the previous kept window's future. Source samples, not grid frames, because a grid frame is
interpolated from the source frames around it, and frames the converter filled in blend the observed frames
around them; the guard, because a history that starts right after a future brackets it (interpolating between
the two gives the future away). The rule runs on one time line per actor, so a recording cut into several
sequences cannot leak across the cut. docs/protocol.md ("Hidden phases") explains the choices.

Kept windows are a subset of the protocol's own windows with the same ids, so a forecast of the whole set
restricted to them (`restrict_prediction`) is a valid hidden-phase file.
"""

import hashlib
import hmac
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum, unique
from pathlib import Path
from typing import Final

import numpy as np

from realim.benchmark.inputs import MapVariant, WindowDataset, export_inputs
from realim.benchmark.prediction import Prediction
from realim.benchmark.protocol import HiddenSpec, Protocol
from realim.benchmark.score import ScoreRecord, Truth, load_truth, score_prediction
from realim.benchmark.windows import WindowIndex, split_index
from realim.errors import ProtocolError
from realim.format.dataset import DatasetReader
from realim.typing import NDArrayBool, NDArrayF64, NDArrayStr

__all__ = [
    "MIN_SECRET_SEED",
    "Half",
    "Halves",
    "dataset_record",
    "export_hidden_inputs",
    "hidden_index",
    "hidden_mask",
    "hidden_rule",
    "hidden_truth",
    "new_salt",
    "regenerable_truth",
    "restrict_prediction",
    "score_halves",
    "split_halves",
    "subset_truth",
    "window_support",
]

# A Sim-IM seed below this is treated as public or guessable: the default datasets use small seeds, and
# `secret_seed` (realim.sim.secret) draws seeds at or above 2**127.
MIN_SECRET_SEED: Final = 2**64


@unique
class Half(StrEnum):
    """A subset of a phase's windows shown on a board: public while the phase runs, private after it closes."""

    PUBLIC = "public"
    PRIVATE = "private"


def hidden_rule(protocol: Protocol) -> HiddenSpec:
    """The protocol's hidden-phase rule.

    Raises:
        ProtocolError: the protocol file defines none.
    """
    if protocol.hidden is None:
        msg = (
            f'protocol \'{protocol.name}\' defines no hidden-phase rule; add "hidden": {{"guard_s": 20.0}} '
            "to its file (docs/protocol.md, Hidden phases)"
        )
        raise ProtocolError(msg)
    return protocol.hidden


def window_support(index: WindowIndex) -> tuple[NDArrayF64, NDArrayF64]:
    """Per window, the first source stamp its history and the last source stamp its future depend on.

    Returns:
        (W,) first history stamps and (W,) last future stamps, seconds since the epoch, in index order.
    """
    first = np.empty(len(index), dtype=np.float64)
    last = np.empty(len(index), dtype=np.float64)
    for s, (track, starts) in enumerate(zip(index.tracks, index.starts, strict=True)):
        rows = slice(int(index.offsets[s]), int(index.offsets[s + 1]))
        first[rows] = track.support_s[starts, 0]  # support bounds grow with the frame, so the first frame's
        last[rows] = track.support_s[starts + index.protocol.window - 1, 1]  # and the last frame's are the ends
    return first, last


def hidden_mask(index: WindowIndex, actors: Sequence[str]) -> NDArrayBool:
    """(W,) True for the windows of `index` a hidden phase scores and serves, by the protocol's `hidden` rule.

    Windows of one actor are taken in order of their future's last source stamp (then index order); each is
    kept when its history's first source stamp lies more than `guard_s` after the last source stamp of the
    previous kept window's future. Taking the earliest-ending window first keeps the most windows any such
    choice can (as in interval scheduling), and is stable when a sequence grows at its end or another actor's
    sequences are added.

    Args:
        index: a set's windows under the protocol.
        actors: (S,) the actor of each sequence of `index`.

    Raises:
        ProtocolError: the protocol defines no hidden rule, or `actors` does not name one per sequence.
    """
    guard_s = hidden_rule(index.protocol).guard_s
    if len(actors) != len(index.sequence_ids):
        msg = f"hidden windows: {len(actors)} actors given for {len(index.sequence_ids)} sequences"
        raise ProtocolError(msg)
    first, last = window_support(index)
    actor_of_window = np.repeat(np.asarray(actors, dtype=str), np.diff(index.offsets))
    keep = np.zeros(len(index), dtype=bool)
    for actor in np.unique(actor_of_window):
        rows = np.flatnonzero(actor_of_window == actor)
        end_s = -np.inf
        for row in rows[np.lexsort((rows, last[rows]))]:
            if first[row] > end_s + guard_s:
                keep[row] = True
                end_s = last[row]
    return keep


def _actors(dataset: DatasetReader, index: WindowIndex) -> list[str]:
    return [dataset.sequence(s).meta.actor for s in index.sequence_ids]


def hidden_index(dataset: DatasetReader, split: str, set_name: str, protocol: Protocol) -> WindowIndex:
    """The windows a hidden phase on one set of a split scores and serves.

    Raises:
        ProtocolError: the split has no such set, or the protocol defines no hidden rule.
    """
    index = split_index(dataset, split, set_name, protocol)
    return index.subset(hidden_mask(index, _actors(dataset, index)))


def subset_truth(truth: Truth, keep: NDArrayBool) -> Truth:
    """The truth of the windows where `keep` ((W,) bool, window order) is True; sequences left without a window
    are dropped, so breakdowns list only the subset's sequences."""
    keep = np.asarray(keep, dtype=bool)
    index = truth.index.subset(keep)
    old = [truth.index.sequence_ids.index(s) for s in index.sequence_ids]
    renumber = np.full(len(truth.index.sequence_ids), -1, dtype=np.int64)
    renumber[old] = np.arange(len(old))
    return replace(
        truth,
        index=index,
        history=truth.history[keep],
        future=truth.future[keep],
        interpolated=truth.interpolated[keep],
        grids=tuple(truth.grids[s] for s in old),
        buildings=tuple(truth.buildings[s] for s in old),
        seq_of_window=renumber[truth.seq_of_window[keep]],
    )


def hidden_truth(dataset: DatasetReader, split: str, set_name: str, protocol: Protocol) -> Truth:
    """The ground truth of a hidden phase's scored windows (what `load_truth` gives for the whole set).

    Raises:
        ProtocolError: the split has no such set, or the protocol defines no hidden rule.
    """
    truth = load_truth(dataset, split, set_name, protocol)
    return subset_truth(truth, hidden_mask(truth.index, _actors(dataset, truth.index)))


def restrict_prediction(pred: Prediction, window_ids: NDArrayStr) -> Prediction:
    """The rows of a prediction for `window_ids`, in that order (e.g. a whole-set forecast cut to a phase's
    windows, or a validated file cut to one half).

    Raises:
        ProtocolError: the prediction lacks some of the windows.
    """
    row_of = {str(w): r for r, w in enumerate(pred.window_ids)}
    missing = [str(w) for w in window_ids if str(w) not in row_of]
    if missing:
        msg = f"prediction lacks {len(missing)} of the {len(window_ids)} windows asked for (first: {missing[0]})"
        raise ProtocolError(msg)
    rows = np.array([row_of[str(w)] for w in window_ids], dtype=np.int64)
    return replace(
        pred,
        window_ids=pred.window_ids[rows],
        joints=pred.joints[rows],
        samples=None if pred.samples is None else pred.samples[rows],
        prob=None if pred.prob is None else pred.prob[rows],
    )


def new_salt() -> str:
    """A fresh site salt for `split_halves` (256 random bits, hex): made once per site and kept secret."""
    return secrets.token_hex(32)


@dataclass(frozen=True)
class Halves:
    """A set's sequences divided into a public and a private half (each in sorted order)."""

    public: tuple[str, ...]
    private: tuple[str, ...]

    def half_of(self, sequence_id: str) -> Half:
        """The half a sequence is in.

        Raises:
            ProtocolError: the sequence is in neither.
        """
        if sequence_id in self.public:
            return Half.PUBLIC
        if sequence_id in self.private:
            return Half.PRIVATE
        msg = f"sequence '{sequence_id}' is in neither half; divide the phase's set again"
        raise ProtocolError(msg)

    def of(self, half: Half) -> tuple[str, ...]:
        """The sequence ids of one half."""
        return self.public if half is Half.PUBLIC else self.private


def _draw(salt: bytes, sequence_id: str) -> float:
    """A uniform number in [0, 1) from the keyed hash of a sequence id."""
    digest = hmac.new(salt, sequence_id.encode(), hashlib.sha256).digest()
    return int.from_bytes(digest[:8], "big") / 2**64


def split_halves(sequence_ids: Sequence[str], salt: str | bytes, *, public_share: float = 0.5) -> Halves:
    """Divide sequences, whole, into a public and a private half.

    Each sequence draws a number in [0, 1) from HMAC-SHA256(salt, id) and is public when it falls below
    `public_share`: the same salt gives the same halves on every run, a sequence's half never depends on the
    other sequences (adding one moves no other), and without the salt nobody can tell or steer the halves.
    With two or more sequences both halves are kept non-empty: if every draw falls on one side, the sequence
    whose draw lies nearest the threshold changes sides.

    Args:
        sequence_ids: the set's sequences.
        salt: the site's secret salt (`new_salt`); a phase may add its name to it for halves of its own.
        public_share: expected share of sequences in the public half, in (0, 1).

    Raises:
        ProtocolError: empty salt, share outside (0, 1), or a repeated sequence id.
    """
    key = salt.encode() if isinstance(salt, str) else bytes(salt)
    if not key:
        msg = "halves need a non-empty site salt; make one with realim.benchmark.hidden.new_salt()"
        raise ProtocolError(msg)
    if not 0.0 < public_share < 1.0:
        msg = f"public_share {public_share} is outside (0, 1)"
        raise ProtocolError(msg)
    ids = sorted(sequence_ids)
    if len(set(ids)) != len(ids):
        msg = f"halves: sequence ids repeat ({sorted({s for s in ids if ids.count(s) > 1})})"
        raise ProtocolError(msg)
    draws = {s: _draw(key, s) for s in ids}
    public = {s for s in ids if draws[s] < public_share}
    if len(ids) >= 2 and len(public) in (0, len(ids)):
        public ^= {min(ids, key=lambda s: abs(draws[s] - public_share))}
    return Halves(public=tuple(s for s in ids if s in public), private=tuple(s for s in ids if s not in public))


def score_halves(
    pred: Prediction, truth: Truth, protocol: Protocol, halves: Halves, *, bootstrap_rounds: int = 1000
) -> dict[Half, ScoreRecord | None]:
    """Score a validated prediction on each half of a phase's windows.

    Args:
        pred: a prediction read against `truth` (`read_prediction(..., expected_ids=truth.index.window_ids())`).
        truth: the phase's truth (`hidden_truth`).
        protocol: the phase's protocol.
        halves: the division of the truth's sequences.
        bootstrap_rounds: resamples of the 95 % intervals.

    Returns:
        The score record of each half; None for a half without windows.

    Raises:
        ProtocolError: a sequence of the truth is in neither half.
    """
    half_of_seq = np.array([halves.half_of(s) for s in truth.index.sequence_ids], dtype=object)
    out: dict[Half, ScoreRecord | None] = {}
    for half in Half:
        keep = half_of_seq[truth.seq_of_window] == half
        if not keep.any():
            out[half] = None
            continue
        sub = subset_truth(truth, keep)
        sub_pred = restrict_prediction(pred, sub.index.window_ids())
        out[half] = score_prediction(sub_pred, sub, protocol, bootstrap_rounds=bootstrap_rounds)
    return out


def dataset_record(dataset: DatasetReader) -> dict[str, str]:
    """The dataset's name and version, as exports and prediction files record them."""
    return {"name": dataset.name, "version": str(dataset.manifest.get("version", ""))}


def export_hidden_inputs(
    dataset: DatasetReader,
    split: str,
    set_name: str,
    protocol: Protocol,
    out: Path,
    *,
    map_variant: MapVariant = MapVariant.FULL,
) -> int:
    """Write what a participant downloads for a hidden phase: the `realim windows` export of its windows only.

    Window ids, histories (map and actor frames), actor transforms, local maps and the histories' interpolated
    flags; never a future. Written aside and renamed into place.

    Returns:
        The window count.

    Raises:
        ProtocolError: no such set, or the protocol defines no hidden rule.
        OutputExistsError: `out` exists already.
    """
    rule = hidden_rule(protocol)
    wds = WindowDataset(dataset, split, set_name, protocol, map_variant=map_variant)
    keep = hidden_mask(wds.index, _actors(dataset, wds.index))
    return export_inputs(
        wds,
        out,
        dataset_meta=dataset_record(dataset),
        split=split,
        set_name=set_name,
        indices=np.flatnonzero(keep),
        windows={"rule": "hidden", "guard_s": rule.guard_s},
    )


def regenerable_truth(dataset: DatasetReader) -> str | None:
    """Why a dataset's truth is not hidden, or None: a Sim-IM dataset made from a public or guessable seed.

    Anyone can rerun `realim synth` with a known seed (the default datasets' are public) or search small ones,
    and so rebuild every future; a site makes its simulated test data with `realim synth canonical --secret-seed`
    (`realim.sim.secret.synth_secret`).
    """
    source = dataset.manifest.get("source", {})
    if not isinstance(source, Mapping) or source.get("kind") != "sim-im":
        return None
    seed = source.get("seed")
    if isinstance(seed, int) and seed >= MIN_SECRET_SEED:
        return None
    return (
        f"dataset '{dataset.name}' is Sim-IM made with seed {seed}, which anyone can regenerate; make the hidden "
        "test data with `realim synth canonical OUT --secret-seed`"
    )
