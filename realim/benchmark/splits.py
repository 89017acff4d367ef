"""Split makers: by sequence, cross-building, and the authors' Real-IM split; validation carved with a seed.

All splits are by whole sequence, so overlapping stride-1 windows never straddle train and validation (the
authors' random 80/20 split of windows leaks; docs/protocol.md).
"""

import math
from collections.abc import Mapping, Sequence
from enum import StrEnum, unique

import numpy as np

from realim.errors import ProtocolError
from realim.format.dataset import Split

__all__ = [
    "AUTHORS_TEST",
    "AUTHORS_TRAIN",
    "SplitKind",
    "authors_realim",
    "by_sequence",
    "cross_building",
    "make_split",
]

# The authors' Real-IM split (iros2024_poseForecasting), by sequence name; their folders carry a "_raw" suffix.
AUTHORS_TRAIN = ("kl_f2_seq1", "kl_f4_seq2", "me_f2_seq2", "op_seq3")
AUTHORS_TEST = ("me_f2_seq1",)


def _carve(ids: Sequence[str], fraction: float, rng: np.random.Generator) -> tuple[list[str], list[str]]:
    """Take round(fraction * n) ids (at least one when there are two or more) out of `ids`, seeded."""
    ids = sorted(ids)
    k = min(len(ids) - 1, max(1, round(fraction * len(ids)))) if len(ids) >= 2 and fraction > 0 else 0
    picked = set(rng.permutation(ids)[:k].tolist())
    return [i for i in ids if i not in picked], [i for i in ids if i in picked]


def by_sequence(ids: Sequence[str], *, seed: int = 0, test_fraction: float = 0.2, val_fraction: float = 0.1) -> Split:
    """A seeded shuffle of whole sequences into train, val and test."""
    rng = np.random.default_rng(seed)
    rest, test = _carve(ids, test_fraction, rng)
    train, val = _carve(rest, val_fraction * len(ids) / max(len(rest), 1), rng)
    return Split(
        name="default",
        sets={"train": tuple(train), "val": tuple(val), "test": tuple(test)},
        description=f"by sequence: seeded shuffle (seed {seed}), {test_fraction:.0%} test, {val_fraction:.0%} val",
    )


def cross_building(
    buildings: Mapping[str, str],
    *,
    test_buildings: Sequence[str] | None = None,
    seed: int = 0,
    val_fraction: float = 0.1,
) -> Split:
    """Test on buildings never seen in training.

    Args:
        buildings: sequence id -> building code.
        test_buildings: the held-out buildings; default one in five (at least one), chosen with the seed.
        seed: seed for the default test buildings and the validation carve.
        val_fraction: share of the training sequences held out for validation.

    Raises:
        ProtocolError: a named test building is unknown, or nothing would be left to train on.
    """
    codes = sorted(set(buildings.values()))
    rng = np.random.default_rng(seed)
    if test_buildings is None:
        test_buildings = sorted(rng.permutation(codes)[: max(1, math.ceil(len(codes) / 5))].tolist())
    unknown = sorted(set(test_buildings) - set(codes))
    if unknown:
        msg = f"cross-building split: unknown test buildings {unknown} (the dataset has {codes})"
        raise ProtocolError(msg)
    if set(test_buildings) >= set(codes):
        msg = "cross-building split: every building is a test building; nothing is left to train on"
        raise ProtocolError(msg)
    test = sorted(s for s, b in buildings.items() if b in test_buildings)
    train, val = _carve([s for s in buildings if s not in test], val_fraction, rng)
    return Split(
        name="cross-building",
        sets={"train": tuple(train), "val": tuple(val), "test": tuple(test)},
        description=f"test buildings {', '.join(test_buildings)} never seen in training; val carved with seed {seed}",
    )


def authors_realim(ids: Sequence[str], *, seed: int = 0, val_fraction: float = 0.0) -> Split:
    """The authors' Real-IM split by name (train kl_f2_seq1, kl_f4_seq2, me_f2_seq2, op_seq3; test me_f2_seq1).

    Sequence ids may carry the authors' "_raw" suffix. A validation set is carved from train only on request
    (with four training sequences, it costs a quarter of the data).

    Raises:
        ProtocolError: a sequence of the split is not in the dataset.
    """
    by_name = {i.removesuffix("_raw"): i for i in ids}
    missing = [n for n in (*AUTHORS_TRAIN, *AUTHORS_TEST) if n not in by_name]
    if missing:
        msg = f"authors' Real-IM split needs sequences {missing}, which the dataset lacks"
        raise ProtocolError(msg)
    train, val = _carve([by_name[n] for n in AUTHORS_TRAIN], val_fraction, np.random.default_rng(seed))
    return Split(
        name="authors",
        sets={"train": tuple(train), "val": tuple(val), "test": tuple(by_name[n] for n in AUTHORS_TEST)},
        description="the authors' Real-IM split (iros2024_poseForecasting): 4 training sequences, me_f2_seq1 test",
    )


@unique
class SplitKind(StrEnum):
    """The split makers, by the name `realim splits make --kind` takes."""

    BY_SEQUENCE = "by-sequence"  # a seeded shuffle of whole sequences
    CROSS_BUILDING = "cross-building"  # held-out buildings
    AUTHORS = "authors"  # the authors' Real-IM split, by sequence name


def make_split(
    kind: SplitKind,
    building_of: Mapping[str, str],
    *,
    test_buildings: Sequence[str] = (),
    seed: int = 0,
    val_fraction: float = 0.1,
) -> Split:
    """A split of the sequences in `building_of` (sequence id -> building code) by one of the makers.

    Raises:
        ProtocolError: the maker cannot split these sequences (see each maker).
    """
    ids = sorted(building_of)
    if kind is SplitKind.BY_SEQUENCE:
        return by_sequence(ids, seed=seed, val_fraction=val_fraction)
    if kind is SplitKind.CROSS_BUILDING:
        return cross_building(building_of, test_buildings=test_buildings or None, seed=seed, val_fraction=val_fraction)
    return authors_realim(ids, seed=seed, val_fraction=val_fraction)
