"""The follow-ahead task on a simulated dataset: the ordering of the controllers, the record, the command."""

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from realim.benchmark.prediction import write_prediction
from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import WindowIndex
from realim.cli import cli
from realim.errors import ProtocolError, SubmissionError
from realim.followahead.task import episodes_of, score_followahead
from realim.format.dataset import open_dataset
from realim.io import read_npz, write_npz
from realim.models.baselines import predict_baseline
from realim.schema import schema_errors

PROTOCOL = load_protocol("realim-v1")


def run(*args: str | Path) -> Result:
    """The CLI's result for these arguments (paths as their strings)."""
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def files(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """cv and oracle prediction files of the default split's test set."""
    folder = tmp_path_factory.mktemp("followahead")
    ds = open_dataset(sim_dataset)
    out = {}
    for method in ("cv", "oracle"):
        out[method] = folder / f"{method}.npz"
        write_prediction(out[method], predict_baseline(method, ds, "default", "test", PROTOCOL))
    return out


@pytest.fixture(scope="module")
def cv_run(sim_dataset: Path, files: dict[str, Path]) -> tuple[Result, dict[str, Any]]:
    """`realim followahead cv.npz --json`: its output and its record."""
    out = files["cv"].with_suffix(".json")
    result = run("followahead", files["cv"], "--dataset", sim_dataset, "--json", out)
    assert result.exit_code == 0, result.output
    return result, json.loads(out.read_text())


@pytest.fixture(scope="module")
def oracle_record(sim_dataset: Path, files: dict[str, Path]) -> dict[str, Any]:
    return dict(score_followahead(files["oracle"], open_dataset(sim_dataset), "default", "test", PROTOCOL))


def test_the_command_prints_table_iii_and_writes_a_schema_valid_record(cv_run: tuple[Result, dict[str, Any]]) -> None:
    result, record = cv_run
    assert schema_errors(record, "followahead") == []
    for label in ("myopic (EKF)", "DP + forecast", "DP + ground truth", "Area", "Tracking", "Distance"):
        assert label in result.output
    assert f"{record['overall']['dp_truth']['area']:.3f}" in result.output
    assert record["method"] == "cv" and not record["oracle"] and record["rig"] == "jiang2024"
    windows = sum(seq["frames"] for seq in record["per_sequence"].values())
    assert record["frames"] == windows == record["overall"]["myopic"]["frames"]


def test_ground_truth_dp_beats_or_equals_the_myopic_controller(cv_run: tuple[Result, dict[str, Any]]) -> None:
    _, record = cv_run
    truth, myopic = record["overall"]["dp_truth"], record["overall"]["myopic"]
    assert truth["tracking_time"] >= myopic["tracking_time"]
    assert truth["area"] >= myopic["area"]
    assert truth["distance"] <= myopic["distance"]


def test_a_forecast_that_is_the_truth_gives_the_upper_bound(
    oracle_record: dict[str, Any], cv_run: tuple[Result, dict[str, Any]]
) -> None:
    assert oracle_record["oracle"]
    assert oracle_record["overall"]["dp_forecast"] == oracle_record["overall"]["dp_truth"]
    for seq in oracle_record["per_sequence"].values():
        assert seq["dp_forecast"] == seq["dp_truth"]
    _, cv = cv_run  # the bounds do not depend on the file scored
    assert cv["overall"]["dp_truth"] == oracle_record["overall"]["dp_truth"]
    assert cv["overall"]["myopic"] == oracle_record["overall"]["myopic"]


def test_a_constant_velocity_forecast_sits_between_the_bounds(cv_run: tuple[Result, dict[str, Any]]) -> None:
    _, record = cv_run
    myopic, cv, truth = (record["overall"][k] for k in ("myopic", "dp_forecast", "dp_truth"))
    assert myopic["tracking_time"] <= cv["tracking_time"] <= truth["tracking_time"]
    assert truth["distance"] <= cv["distance"] <= myopic["distance"]


def test_a_file_for_another_dataset_is_refused_in_one_line(
    sim_dataset: Path, files: dict[str, Path], tmp_path: Path
) -> None:
    arrays = read_npz(files["cv"])
    meta = json.loads(str(arrays["metadata"]))
    meta["dataset"]["name"] = "real-im"
    arrays["metadata"] = np.array(json.dumps(meta))
    write_npz(tmp_path / "other.npz", arrays)
    result = run("followahead", tmp_path / "other.npz", "--dataset", sim_dataset, "--json", tmp_path / "r.json")
    assert result.exit_code == 2 and "made for dataset 'real-im', scoring dataset 'sim-im'" in result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.output
    assert not (tmp_path / "r.json").exists()


def test_a_file_not_covering_the_stride_1_windows_is_refused_in_one_line(
    sim_dataset: Path, files: dict[str, Path], tmp_path: Path
) -> None:
    arrays = read_npz(files["cv"])
    arrays["joints"], arrays["window_id"] = arrays["joints"][::2], arrays["window_id"][::2]  # every other window
    write_npz(tmp_path / "strided.npz", arrays)
    result = run("followahead", tmp_path / "strided.npz", "--dataset", sim_dataset)
    assert result.exit_code == 2 and "window ids are missing" in result.stderr
    assert result.stderr.count("\n") == 1


def test_a_protocol_that_is_not_stride_1_and_an_existing_output_are_refused(
    sim_dataset: Path, files: dict[str, Path], tmp_path: Path
) -> None:
    doc = json.loads((Path(__file__).parents[2] / "realim/benchmark/protocols/realim-v1.json").read_text())
    doc["name"], doc["stride"] = "every-other", 2
    (tmp_path / "p.json").write_text(json.dumps(doc))
    with pytest.raises(ProtocolError, match="has stride 2; follow-ahead acts every frame"):
        score_followahead(files["cv"], open_dataset(sim_dataset), "default", "test", load_protocol(tmp_path / "p.json"))
    (tmp_path / "taken.json").write_text("{}")
    result = run("followahead", files["cv"], "--dataset", sim_dataset, "--json", tmp_path / "taken.json")
    assert result.exit_code == 2 and "exists already" in result.stderr
    assert (tmp_path / "taken.json").read_text() == "{}"


def test_a_prediction_for_another_set_is_refused(sim_dataset: Path, files: dict[str, Path]) -> None:
    with pytest.raises(SubmissionError, match=r"metadata\.set is 'test', scoring set 'val'"):
        score_followahead(files["cv"], open_dataset(sim_dataset), "default", "val", PROTOCOL)


def test_episodes_break_at_gaps_and_every_max_frames() -> None:
    starts = np.array([0, 1, 2, 3, 4, 5, 6, 10, 11, 12, 13, 14])  # a gap after window 6
    index = WindowIndex(PROTOCOL, ("s",), (), (starts,), np.array([0, starts.size]))
    episodes = episodes_of(index, 0, 3)
    now = PROTOCOL.history - 1  # an episode acts at each window's last history frame
    assert [list(e.frames - now) for e in episodes] == [[0, 1, 2], [3, 4, 5], [6], [10, 11, 12], [13, 14]]
    assert [list(e.windows) for e in episodes] == [[0, 1, 2], [3, 4, 5], [6], [7, 8, 9], [10, 11]]
