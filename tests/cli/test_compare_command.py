"""`realim compare` end to end: files made by `realim predict`, bad input in one line with exit status 2."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from realim.cli import cli
from realim.io import read_npz, write_npz
from realim.schema import schema_errors


def run(*args: str | Path) -> Result:
    """The CLI's result for these arguments (paths as their strings)."""
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def files(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """cv, zero and oracle forecasts of the default test set, and the oracle moved 100 / 200 mm along x."""
    out = tmp_path_factory.mktemp("compare")
    paths = {}
    for method in ("cv", "zero", "oracle"):
        paths[method] = out / f"{method}.npz"
        assert run("predict", "--method", method, "--dataset", sim_dataset, "-o", paths[method]).exit_code == 0
    for mm in (100, 200):
        arrays = read_npz(paths["oracle"])
        arrays["joints"] = arrays["joints"] + np.array([mm / 1000, 0.0, 0.0], dtype=np.float32)
        meta = json.loads(str(arrays["metadata"]))
        arrays["metadata"] = np.array(json.dumps({**meta, "method": f"shift{mm}", "oracle": False}))
        paths[f"shift{mm}"] = out / f"shift{mm}.npz"
        write_npz(paths[f"shift{mm}"], arrays)
    return paths


def test_compare_reports_every_horizon_and_writes_the_record(
    files: dict[str, Path], sim_dataset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "cmp.json"
    result = run("compare", files["cv"], files["zero"], "--dataset", sim_dataset, "--rounds", "300", "--json", out)
    assert result.exit_code == 0, result.output
    record = json.loads(out.read_text())
    assert schema_errors(record, "compare") == []
    assert list(record["path_mm"]) == ["0.5s", "1.0s", "1.5s", "2.0s", "3.0s", "mean2s", "mean3s"]
    cv_score = tmp_path / "cv.json"
    assert run("score", files["cv"], "--dataset", sim_dataset, "--json", cv_score).exit_code == 0
    scored = json.loads(cv_score.read_text())
    for label, row in record["path_mm"].items():  # A's side is what `realim score` says of A
        assert row["a_mm"] == pytest.approx(scored["path_mm"][label], abs=1e-3)
        assert row["difference_mm"] == pytest.approx(row["a_mm"] - row["b_mm"], abs=2e-3)
    assert record["intervals"]["method"] == scored["intervals"]["method"] == "blocks"
    assert f"{record['path_mm']['mean3s']['difference_mm']:.1f}" in result.output
    assert "(the primary comparison)" in result.output.splitlines()[-1]


def test_a_known_shift_is_told_apart_and_a_file_from_itself_is_not(files: dict[str, Path], sim_dataset: Path) -> None:
    result = run("compare", files["shift100"], files["shift200"], "--dataset", sim_dataset, "--rounds", "200")
    assert result.exit_code == 0, result.output
    assert "-100.0" in result.output and "A is better than B at 95 %" in result.output
    same = run("compare", files["cv"], files["cv"], "--dataset", sim_dataset, "--rounds", "200")
    assert same.exit_code == 0 and "A and B are not distinguishable at 95 %" in same.output


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("windows", "3 window ids are missing"),
        ("dataset", "made for dataset {'name': 'elsewhere'"),
        ("protocol", "made for protocol 'realim-v1', scoring 'paper'"),
        ("set", "metadata.set is 'val', scoring set 'test'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    files: dict[str, Path], sim_dataset: Path, tmp_path: Path, change: str, message: str
) -> None:
    b, extra = tmp_path / "b.npz", []
    if change == "set":
        assert run("predict", "--method", "cv", "--dataset", sim_dataset, "--set", "val", "-o", b).exit_code == 0
    elif change == "protocol":
        b, extra = files["zero"], ["--protocol", "paper"]
    else:
        arrays = read_npz(files["zero"])
        if change == "windows":
            arrays["joints"], arrays["window_id"] = arrays["joints"][:-3], arrays["window_id"][:-3]
        else:
            meta = json.loads(str(arrays["metadata"]))
            arrays["metadata"] = np.array(json.dumps({**meta, "dataset": {"name": "elsewhere", "version": "9"}}))
        write_npz(b, arrays)
    out = tmp_path / "never.json"
    result = run("compare", files["cv"], b, "--dataset", sim_dataset, *extra, "--json", out)
    assert result.exit_code == 2 and message in result.stderr, result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.output and not out.exists()


def test_an_existing_json_is_refused_before_scoring(files: dict[str, Path], sim_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "taken.json"
    out.write_text("{}")
    result = run("compare", files["cv"], files["zero"], "--dataset", sim_dataset, "--json", out)
    assert result.exit_code == 2 and "exists already" in result.stderr and out.read_text() == "{}"
