"""Converted sequences against the truth they were simulated from (issue: raw recordings, section 4)."""

import json
from pathlib import Path

import pytest
from raw_recordings import converted, recording

from realim.roundtrip import Accuracy, compare_folders


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory: pytest.TempPathFactory) -> Accuracy:
    return compare_folders(
        converted(tmp_path_factory, "noise_free"), recording(tmp_path_factory, "noise_free") / "truth"
    )


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory) -> Accuracy:
    return compare_folders(converted(tmp_path_factory, "noisy"), recording(tmp_path_factory, "noisy") / "truth")


def test_joints_root_robot_and_map_with_exact_keypoints(noise_free: Accuracy) -> None:
    a = noise_free
    assert a.frames > 75 and a.coverage > 0.5  # 9 s of keypoints at 15 Hz
    assert a.mpjpe_mm <= 30.0
    assert a.root_path_mm <= 30.0
    assert a.robot_position_max_mm <= 20.0 and a.robot_heading_max_deg <= 0.5
    assert a.map_occupied_agreement >= 0.9


def test_joints_and_root_with_detector_noise_and_a_clock_offset(
    noisy: Accuracy, tmp_path_factory: pytest.TempPathFactory
) -> None:
    a = noisy
    assert a.mpjpe_mm <= 60.0 and a.root_path_mm <= 30.0
    assert a.robot_position_max_mm <= 20.0 and a.robot_heading_max_deg <= 0.5
    report = json.loads((converted(tmp_path_factory, "noisy") / "sequence.json").read_text())["report"]
    assert report["clock"]["rear_offset_ms"] == pytest.approx(-25.0, abs=2.0)


def test_accuracy_compares_against_an_independent_truth(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The comparison itself: the truth against itself is exact, a shifted copy is off by the shift."""
    import shutil

    import numpy as np

    from realim.format.sequence import read_sequence, write_sequence

    truth_dir = recording(tmp_path_factory, "noise_free") / "truth"
    truth = read_sequence(truth_dir)
    same = compare_folders(truth_dir, truth_dir)
    assert same.mpjpe_mm == 0.0 and same.robot_position_max_mm == 0.0 and same.map_occupied_agreement == 1.0
    import dataclasses

    shifted = dataclasses.replace(
        truth,
        human=dataclasses.replace(
            truth.human, joints_map=truth.human.joints_map + np.array([0.03, 0.0, 0.0], np.float32)
        ),
    )
    out = tmp_path_factory.mktemp("shifted") / "s"
    write_sequence(shifted, out)
    off = compare_folders(out, truth_dir)
    assert off.mpjpe_mm == pytest.approx(30.0, abs=0.01) and off.root_path_mm == pytest.approx(30.0, abs=0.01)
    assert off.root_relative_mpjpe_mm == pytest.approx(0.0, abs=0.01)
    shutil.rmtree(out)


def test_raw_roundtrip_converts_each_recording_once_and_compares(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """The README job's check: recordings under out/raw are converted into out/converted and compared."""
    from raw_recordings import SEQ, rig_of

    from realim.format.validate import validate_path
    from realim.roundtrip import raw_roundtrip
    from realim.sim.recording import RawConfig
    from realim.sim.synth import SynthConfig

    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / SEQ).symlink_to(recording(tmp_path_factory, "formats"))  # simulated already: reused
    config = SynthConfig(buildings=1, sequences_per_building=1, minutes=0.1, seed=3)
    first = raw_roundtrip(tmp_path, config, RawConfig(rig=rig_of("formats")))
    converted_dir = tmp_path / "converted" / SEQ
    assert list(first) == [SEQ] and validate_path(converted_dir) == []
    assert first[SEQ].frames > 0 and first[SEQ].robot_position_max_mm <= 20.0
    stamp = (converted_dir / "sequence.json").stat().st_mtime_ns
    again = raw_roundtrip(tmp_path, config, RawConfig(rig=rig_of("formats")))
    assert (again[SEQ].frames, again[SEQ].mpjpe_mm) == (first[SEQ].frames, first[SEQ].mpjpe_mm)
    assert (converted_dir / "sequence.json").stat().st_mtime_ns == stamp  # not converted again
