import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner, Result

from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import split_index
from realim.cli import cli
from realim.format.dataset import open_dataset
from realim.io import read_npz, write_npz


def run(*args: str | Path) -> Result:
    """The CLI's result for these arguments (paths as their strings)."""
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_predict_then_score_with_json(sim_dataset: Path, tmp_path: Path) -> None:
    pred = tmp_path / "cv.npz"
    assert run("predict", "--method", "cv", "--dataset", sim_dataset, "-o", pred).exit_code == 0
    result = run("score", pred, "--dataset", sim_dataset, "--json", tmp_path / "cv.json")
    assert result.exit_code == 0, result.output
    stored = json.loads((tmp_path / "cv.json").read_text())
    assert list(stored)[:6] == ["protocol", "protocol_sha256", "split", "set", "windows", "path_mm"]
    assert list(stored["path_mm"]) == ["0.5s", "1.0s", "1.5s", "2.0s", "3.0s", "mean2s", "mean3s"]
    assert f"{stored['path_mm']['3.0s']:.1f}" in result.output
    again = run("score", pred, "--dataset", sim_dataset, "--json", tmp_path / "cv.json")
    assert again.exit_code == 2 and "exists already" in again.stderr


def test_score_rejects_a_broken_file_in_one_line(sim_dataset: Path, tmp_path: Path) -> None:
    pred = tmp_path / "cv.npz"
    run("predict", "--method", "cv", "--dataset", sim_dataset, "-o", pred)
    arrays = read_npz(pred)
    arrays["joints"] = arrays["joints"][:-3]
    arrays["window_id"] = arrays["window_id"][:-3]
    write_npz(tmp_path / "short.npz", arrays)
    result = run("score", tmp_path / "short.npz", "--dataset", sim_dataset)
    assert result.exit_code == 2 and "3 window ids are missing" in result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.output
    other = run("score", pred, "--dataset", sim_dataset, "--protocol", "paper")
    assert other.exit_code == 2 and "made for protocol 'realim-v1'" in other.stderr


def test_windows_export_withholds_futures(sim_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "inputs.npz"
    result = run("windows", "--dataset", sim_dataset, "--split", "default", "--set", "test", "-o", out)
    assert result.exit_code == 0, result.output
    a = read_npz(out)
    assert set(a) == {"window_id", "history_map", "history_actor", "T_map_actor", "local_map", "interpolated",
                      "metadata"}  # fmt: skip
    meta = json.loads(str(a["metadata"]))
    assert meta["futures"] == "withheld" and meta["protocol"] == "realim-v1"
    index = split_index(open_dataset(sim_dataset), "default", "test", load_protocol("realim-v1"))
    assert a["window_id"].tolist() == index.window_ids().tolist()
    assert a["history_map"].shape == (len(index), 15, 18, 3) and a["local_map"].shape == (len(index), 40, 40)
    assert np.allclose(a["history_actor"][:, -1, 17], 0.0, atol=1e-5)
    assert a["local_map"].max() > 0  # walls near the person show up
    unknown = tmp_path / "unknown.npz"
    assert run("windows", "--dataset", sim_dataset, "--map", "unknown", "-o", unknown).exit_code == 0
    assert (read_npz(unknown)["local_map"] == -1).all()


def test_splits_list_make_check(sim_dataset: Path, tmp_path: Path) -> None:
    listed = run("splits", "list", sim_dataset)
    assert listed.exit_code == 0 and "default" in listed.output and "cross-building" in listed.output
    out = tmp_path / "xb.json"
    made = run("splits", "make", sim_dataset, "--kind", "cross-building", "--test-building", "hb", "-o", out)
    assert made.exit_code == 0, made.output
    split = json.loads(out.read_text())
    assert split["sets"]["test"] == ["hb_f2_seq1", "hb_f2_seq2"]
    assert run("splits", "check", sim_dataset, out).exit_code == 0
    pred = tmp_path / "zero.npz"
    assert run("predict", "--method", "zero", "--dataset", sim_dataset, "--split", out, "-o", pred).exit_code == 0
    assert run("score", pred, "--dataset", sim_dataset, "--split", out).exit_code == 0
    missing = run("splits", "make", sim_dataset, "--kind", "authors", "-o", tmp_path / "a.json")
    assert missing.exit_code == 2 and "needs sequences" in missing.stderr
    split["sets"]["val"] = ["hb_f2_seq1"]
    (tmp_path / "bad.json").write_text(json.dumps(split))
    bad = run("splits", "check", sim_dataset, tmp_path / "bad.json")
    assert bad.exit_code == 2 and "is in both" in bad.stderr
