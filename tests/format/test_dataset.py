import json
from pathlib import Path

import pytest

from realim.errors import FormatError
from realim.format.dataset import Split, dataset_writer, open_dataset
from realim.format.sequence import read_sequence


def test_reader_lists_sequences_and_splits(sim_dataset: Path) -> None:
    ds = open_dataset(sim_dataset)
    assert ds.name == "sim-im"
    assert ds.sequence_ids == ["ha_f1_seq1", "ha_f1_seq2", "hb_f2_seq1", "hb_f2_seq2"]
    assert set(ds.split_names) == {"default", "cross-building"}
    xb = ds.split("cross-building")
    buildings = {e["id"]: e["building"] for e in ds.manifest["sequences"]}
    test_b = {buildings[s] for s in xb.sets["test"]}
    train_b = {buildings[s] for s in (*xb.sets["train"], *xb.sets["val"])}
    assert test_b and not test_b & train_b
    with pytest.raises(FormatError, match="no sequence 'nope'"):
        ds.sequence("nope")
    with pytest.raises(FormatError, match="no split 'nope'"):
        ds.split("nope")


def test_split_from_file(sim_dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(sim_dataset)
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(Split("mine", {"test": ("ha_f1_seq1",)}).to_json()))
    assert ds.split(str(path)).sets == {"test": ("ha_f1_seq1",)}
    path.write_text(json.dumps(Split("mine", {"test": ("zz_f1_seq1",)}).to_json()))
    with pytest.raises(FormatError, match="names sequence 'zz_f1_seq1', which the dataset lacks"):
        ds.split(str(path))


def test_split_sets_must_be_disjoint() -> None:
    with pytest.raises(ValueError, match="is in both 'a' and 'b'"):
        Split("x", {"a": ("s1",), "b": ("s1",)})


def test_writer_leaves_nothing_when_interrupted(sim_dataset: Path, tmp_path: Path) -> None:
    seq = read_sequence(next(open_dataset(sim_dataset).sequences()).path)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt), dataset_writer(out, "x") as builder:
        builder.add(seq)
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_a_split_with_unknown_ids(sim_dataset: Path, tmp_path: Path) -> None:
    seq = read_sequence(next(open_dataset(sim_dataset).sequences()).path)
    with pytest.raises(ValueError, match="names sequences not in the dataset: zz"), \
            dataset_writer(tmp_path / "ds", "x") as builder:  # fmt: skip
        builder.add(seq)
        builder.add_split(Split("bad", {"test": ("zz",)}))
    assert not (tmp_path / "ds").exists()
