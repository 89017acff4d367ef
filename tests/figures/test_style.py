"""The house style: exact bytes for the same figure, paper widths, fonts embedded in PDF, supported formats."""

from pathlib import Path

import pytest

from realim.errors import OutputExistsError
from realim.figures.errors import error_figure, load_records
from realim.figures.style import FigureError, Width, save_figure


@pytest.mark.parametrize("suffix", [".svg", ".pdf", ".png"])
def test_the_same_figure_gives_the_same_bytes(score_records: dict[str, Path], tmp_path: Path, suffix: str) -> None:
    paths = [score_records["cv"], score_records["zero"]]
    outs = [tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"]
    for out in outs:  # two figures drawn from scratch, as two runs of the command would
        save_figure(error_figure(load_records(paths)), out)
    assert outs[0].read_bytes() == outs[1].read_bytes()


def test_widths_fonts_and_metadata(score_records: dict[str, Path], tmp_path: Path) -> None:
    curves = load_records([score_records["cv"]])
    assert error_figure(curves, width=Width.ONE).get_size_inches()[0] == pytest.approx(3.5)
    fig = error_figure(curves, width=Width.TWO)
    assert fig.get_size_inches()[0] == pytest.approx(7.16)
    save_figure(fig, tmp_path / "f.pdf")
    pdf = (tmp_path / "f.pdf").read_bytes()
    assert b"/FontFile2" in pdf and b"DejaVuSans" in pdf and b"/Type3" not in pdf  # TrueType embedded
    assert b"CreationDate" not in pdf
    save_figure(fig, tmp_path / "f.svg")
    svg = (tmp_path / "f.svg").read_text()
    assert "<dc:date>" not in svg and "realim" in svg and "<text" not in svg  # glyphs as outlines


def test_unsupported_formats_and_existing_files_are_refused(score_records: dict[str, Path], tmp_path: Path) -> None:
    fig = error_figure(load_records([score_records["cv"]]))
    with pytest.raises(FigureError, match=r"f\.jpg: figures are written as \.svg, \.pdf, \.png"):
        save_figure(fig, tmp_path / "f.jpg")
    (tmp_path / "f.svg").write_text("mine")
    with pytest.raises(OutputExistsError):
        save_figure(fig, tmp_path / "f.svg")
    assert (tmp_path / "f.svg").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["f.svg"]
