import pytest

from realim.benchmark.splits import SplitKind, authors_realim, by_sequence, cross_building, make_split
from realim.errors import ProtocolError

IDS = [f"{b}_f1_seq{i}" for b in ("ha", "hb", "hc", "hd", "he") for i in (1, 2)]
BUILDINGS = {i: i[:2] for i in IDS}


def test_by_sequence_is_seeded_disjoint_and_complete() -> None:
    a, b, c = by_sequence(IDS, seed=1), by_sequence(IDS, seed=1), by_sequence(IDS, seed=2)
    assert a == b and a != c
    members = [i for ids in a.sets.values() for i in ids]
    assert sorted(members) == sorted(IDS)
    assert (len(a.sets["train"]), len(a.sets["val"]), len(a.sets["test"])) == (7, 1, 2)


def test_cross_building_never_trains_on_a_test_building() -> None:
    split = cross_building(BUILDINGS, seed=4)
    test_b = {BUILDINGS[i] for i in split.sets["test"]}
    assert len(test_b) == 1
    assert not test_b & {BUILDINGS[i] for i in (*split.sets["train"], *split.sets["val"])}
    named = cross_building(BUILDINGS, test_buildings=["hb", "he"])
    assert {BUILDINGS[i] for i in named.sets["test"]} == {"hb", "he"}
    with pytest.raises(ProtocolError, match="unknown test buildings"):
        cross_building(BUILDINGS, test_buildings=["zz"])
    with pytest.raises(ProtocolError, match="nothing is left to train on"):
        cross_building(BUILDINGS, test_buildings=["ha", "hb", "hc", "hd", "he"])


def test_authors_split_by_name_with_or_without_the_raw_suffix() -> None:
    real = ["kl_f2_seq1_raw", "kl_f4_seq2_raw", "me_f2_seq2_raw", "op_seq3_raw", "me_f2_seq1_raw", "op_seq1_raw"]
    split = authors_realim(real)
    assert split.sets["test"] == ("me_f2_seq1_raw",) and len(split.sets["train"]) == 4 and split.sets["val"] == ()
    assert authors_realim([r.removesuffix("_raw") for r in real], val_fraction=0.25).sets["val"] != ()
    with pytest.raises(ProtocolError, match=r"needs sequences \['op_seq3'\]"):
        authors_realim(real[:3] + real[4:])


def test_make_split_dispatches_every_kind_to_its_maker() -> None:
    building_of = {f"s{i}": "ha" if i < 4 else "hb" for i in range(8)}
    ids = sorted(building_of)
    expected = {
        SplitKind.BY_SEQUENCE: by_sequence(ids, seed=4),
        SplitKind.CROSS_BUILDING: cross_building(building_of, test_buildings=["hb"], seed=4),
    }
    for kind, split in expected.items():
        assert make_split(kind, building_of, test_buildings=["hb"], seed=4).sets == split.sets
    assert list(make_split(SplitKind.CROSS_BUILDING, building_of, test_buildings=["hb"]).sets["test"]) == ids[4:]
    with pytest.raises(ProtocolError, match="authors' Real-IM split needs sequences"):
        make_split(SplitKind.AUTHORS, building_of)


def test_the_command_offers_every_split_kind() -> None:
    from realim.cli.protocol_commands import SPLIT_KINDS

    assert tuple(k.value for k in SplitKind) == SPLIT_KINDS
