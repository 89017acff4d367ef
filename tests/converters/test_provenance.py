"""The inputs' sha256 and sizes (the sequence's provenance), hashed on a thread beside the conversion."""

import hashlib
from pathlib import Path

import pytest

from realim.converters.provenance import InputHashes, input_files


def test_files_and_folders_are_listed_by_name_with_their_checksums(tmp_path: Path) -> None:
    bag = tmp_path / "run_0.bag"
    bag.write_bytes(b"bag bytes")
    ros2 = tmp_path / "run_ros2"
    (ros2 / "data").mkdir(parents=True)
    (ros2 / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (ros2 / "data" / "run_0.db3").write_bytes(bytes(range(256)) * 100)
    files = InputHashes([ros2, bag]).result()
    assert [f.name for f in files] == ["run_0.bag", "run_ros2/data/run_0.db3", "run_ros2/metadata.yaml"]
    for f in files:
        data = (tmp_path / f.name).read_bytes()
        assert f.sha256 == hashlib.sha256(data).hexdigest() and f.bytes == len(data)
    assert files == input_files([bag, ros2])


def test_an_unreadable_input_is_raised_by_result_not_lost_on_the_thread(tmp_path: Path) -> None:
    hashes = InputHashes([tmp_path / "gone.bag"])
    with pytest.raises(FileNotFoundError, match=r"gone\.bag"):
        hashes.result()
