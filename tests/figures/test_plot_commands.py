"""`realim plot window|errors|dataset` as commands: they write the figure; bad input is one line, exit 2, no file."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from test_core_install import realim_without_extras

from realim.cli import cli


def run(*args: str) -> tuple[int, str]:
    done = CliRunner().invoke(cli, ["plot", *args])
    return done.exit_code, done.output


def test_each_command_writes_its_figure(
    sim_dataset: Path, sim_predictions: dict[str, Path], score_records: dict[str, Path], tmp_path: Path
) -> None:
    window = tmp_path / "worst.pdf"
    code, out = run("window", str(sim_dataset), "-p", str(sim_predictions["cv"]), "--worst", "2", "--by", "pose",
                    "--pose", "1", "--pose", "3", "-o", str(window))  # fmt: skip
    assert code == 0 and out.startswith(f"wrote {window}: 2 windows, ") and window.read_bytes()[:5] == b"%PDF-"
    errors = tmp_path / "errors.png"
    code, out = run("errors", str(score_records["cv"]), str(score_records["zero"]), "--per-building", "-o",
                    str(errors))  # fmt: skip
    assert code == 0 and out.startswith(f"wrote {errors}: 2 methods") and errors.read_bytes()[:4] == b"\x89PNG"
    overview = tmp_path / "dataset.svg"
    code, out = run("dataset", str(sim_dataset), "--width", "one", "-o", str(overview))
    assert code == 0 and "2 maps, 4 tracks" in out and overview.read_text().startswith("<?xml")


def test_the_default_output_is_svg(line_dataset: Path, line_predictions: dict[str, Path], tmp_path: Path,
                                   monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    code, out = run("window", str(line_dataset), "--window", "line_f1_seq1.0", "-p", str(line_predictions["left"]))
    assert code == 0 and out.startswith("wrote window.svg: 1 window")
    assert (tmp_path / "window.svg").read_text().startswith("<?xml")


def bad(args: list[str], message: str, folder: Path) -> None:
    before = sorted(folder.iterdir())
    code, out = run(*args)
    assert code == 2 and out.count("\n") == 1 and out.startswith("realim: error: "), out
    assert message in out, out
    assert sorted(folder.iterdir()) == before


def test_bad_input_is_one_line_with_exit_2_and_nothing_written(
    sim_dataset: Path, line_dataset: Path, line_predictions: dict[str, Path], score_records: dict[str, Path],
    tmp_path: Path,
) -> None:  # fmt: skip
    out = str(tmp_path / "fig.svg")
    bad(["window", str(line_dataset), "--window", "line_f1_seq1.999", "-o", out],
        "window 'line_f1_seq1.999' is not in split 'default' set 'test' under realim-v1", tmp_path)  # fmt: skip
    bad(["window", str(sim_dataset), "--window", "x", "-p", str(line_predictions["left"]), "-o", out],
        "left.npz: ", tmp_path)  # fmt: skip
    bad(["window", str(line_dataset), "--worst", "3", "-o", out], "--worst ranks the windows of a prediction file",
        tmp_path)  # fmt: skip
    bad(["window", str(line_dataset), "--window", "line_f1_seq1.0", "-o", str(tmp_path / "fig.gif")],
        "fig.gif: figures are written as .svg, .pdf, .png", tmp_path)  # fmt: skip
    other = tmp_path / "paper.json"
    other.write_text(json.dumps({**json.loads(score_records["zero"].read_text()), "protocol": "paper"}))
    bad(["errors", str(score_records["cv"]), str(other), "-o", out], "scored under protocol 'paper'", tmp_path)
    existing = tmp_path / "exists.svg"
    existing.write_text("mine")
    bad(["dataset", str(line_dataset), "-o", str(existing)], "exists", tmp_path)
    assert existing.read_text() == "mine"


def test_without_matplotlib_the_command_names_the_view_extra(line_dataset: Path, tmp_path: Path) -> None:
    done = realim_without_extras("plot", "dataset", str(line_dataset), "-o", str(tmp_path / "d.svg"))
    assert done.returncode == 2 and done.stderr.strip() == (
        "realim: error: this command needs the 'view' extra (No module named 'matplotlib'); install it with: "
        "pip install 'realim[view]'"
    )
    assert list(tmp_path.iterdir()) == []
