from pathlib import Path

import numpy as np
import pytest

from realim.benchmark.protocol import load_protocol
from realim.benchmark.score import score_file
from realim.benchmark.windows import split_index
from realim.errors import SubmissionError
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.io import read_npz
from realim.viewer.forecasts import Forecasts, Metric, horizon_table, load_forecasts, rank_windows

PROTOCOL = load_protocol("realim-v1")


def load(dataset: Path, files: list[Path]) -> Forecasts:
    return load_forecasts(open_dataset(dataset), files, split="default", set_name="test", protocol=PROTOCOL)


def test_per_window_errors_match_the_truth(sim_dataset: Path, baseline_files: dict[str, Path]) -> None:
    fc = load(sim_dataset, [baseline_files["cv"], baseline_files["zero"]])
    index = split_index(open_dataset(sim_dataset), "default", "test", PROTOCOL)
    assert fc.window_ids.tolist() == index.window_ids().tolist()
    assert [f.label for f in fc.files] == ["cv", "zero"]
    zero = fc.files[1]
    # zero velocity stays at the last observed root: its 3.0 s error is the true displacement over 3 s
    col = fc.labels.index("3.0s")
    moved = np.linalg.norm(fc.future[:, 14, ROOT, :2] - fc.history[:, -1, ROOT, :2], axis=-1) * 1000.0
    np.testing.assert_allclose(zero.path_mm[:, col], moved, rtol=1e-5, atol=1e-3)
    # the per-window errors average to what `realim score` reports
    scored = score_file(baseline_files["cv"], open_dataset(sim_dataset), "default", "test", PROTOCOL)
    cv_pose_mm, scored_pose_mm = fc.files[0].pose_mm, scored["pose_mm"]
    assert cv_pose_mm is not None and scored_pose_mm is not None  # cv forecasts every joint
    for k, label in enumerate(fc.labels):
        assert np.nanmean(fc.files[0].path_mm[:, k]) == pytest.approx(scored["path_mm"][label], abs=1e-3)
        assert np.nanmean(cv_pose_mm[:, k]) == pytest.approx(scored_pose_mm[label], abs=1e-3)


def test_window_presents_are_the_last_history_stamps(sim_dataset: Path, baseline_files: dict[str, Path]) -> None:
    fc = load(sim_dataset, [baseline_files["cv"]])
    seq_id = fc.sequence_ids[0]
    windows = fc.windows_of(seq_id)
    assert windows.size > 10 and (np.diff(fc.present_s[windows]) > 0).all()
    start = int(str(fc.window_ids[windows[3]]).rsplit(".", 1)[1])
    t0 = np.ceil(read_npz(sim_dataset / seq_id / "human.npz")["t"][0] * PROTOCOL.rate_hz - 1e-6) / PROTOCOL.rate_hz
    assert fc.present_s[windows[3]] == pytest.approx(t0 + (start + PROTOCOL.history - 1) / PROTOCOL.rate_hz)
    assert fc.window_at(windows, fc.present_s[windows[3]] + 0.01) == windows[3]
    assert fc.window_at(windows, fc.present_s[windows[0]] - 100.0) == windows[0]
    assert fc.windows_of("no_such_sequence").size == 0 and fc.window_at(fc.windows_of("x"), 0.0) is None


def test_windows_rank_worst_first_with_missing_values_last() -> None:
    errors = np.array([[1.0, 5.0], [2.0, np.nan], [3.0, 9.0], [4.0, 1.0]])
    assert rank_windows(errors, np.arange(4), 1).tolist() == [2, 0, 3, 1]
    assert rank_windows(errors, np.array([3, 1]), 0).tolist() == [3, 1]


def test_files_with_the_same_method_get_their_file_name(
    sim_dataset: Path, baseline_files: dict[str, Path], tmp_path: Path
) -> None:
    copy = tmp_path / "again.npz"
    copy.write_bytes(baseline_files["cv"].read_bytes())
    fc = load(sim_dataset, [baseline_files["cv"], copy])
    assert [f.label for f in fc.files] == ["cv (cv.npz)", "cv (again.npz)"]
    table = horizon_table(fc, 0).splitlines()
    assert table[0].startswith("| file | metric | 0.5s") and len(table) == 2 + 2 * len(Metric)
    assert f"{fc.files[1].path_mm[0, 0]:.0f}" in table[4]


def test_a_file_for_another_dataset_is_refused(other_dataset: Path, baseline_files: dict[str, Path]) -> None:
    with pytest.raises(SubmissionError, match=r"cv\.npz: \d+ window ids are"):
        load(other_dataset, [baseline_files["cv"]])
