"""Error-curve figures: the lines and bands are the records' numbers, at the horizons' times."""

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from figures.figure_cases import V1
from matplotlib.collections import PolyCollection

from realim.benchmark.protocol import load_protocol
from realim.figures.errors import error_figure, horizon_seconds, load_records
from realim.figures.style import FigureError, method_color


def record(path: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(path.read_text())
    return doc


def write(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(json.dumps(doc))
    return path


def test_horizons_sit_at_their_mean_time_ahead() -> None:
    assert horizon_seconds(V1) == pytest.approx({"0.5s": 0.5, "1.0s": 1.0, "1.5s": 1.5, "2.0s": 2.0, "3.0s": 3.0})
    # the paper protocol's 1.5 s is the mean of frames 7 and 8: 1.6 s and 1.8 s ahead
    assert horizon_seconds(load_protocol("paper"))["1.5s"] == pytest.approx(1.7)


def test_lines_and_bands_are_the_records_numbers(score_records: dict[str, Path]) -> None:
    curves = load_records([score_records["cv"], score_records["zero"]])
    fig = error_figure(curves)
    path_ax, pose_ax = fig.axes[:2]
    assert path_ax.get_ylabel() == "path error (mm)" and pose_ax.get_ylabel() == "pose error (mm)"
    labels = list(horizon_seconds(V1))
    for k, method in enumerate(("cv", "zero")):
        doc = record(score_records[method])
        for ax, key in ((path_ax, "path_mm"), (pose_ax, "pose_mm")):
            line = ax.lines[k]
            assert line.get_label() == method and line.get_color() == method_color(k)
            assert np.allclose(line.get_xdata(), [0.5, 1.0, 1.5, 2.0, 3.0])
            assert np.allclose(line.get_ydata(), [doc[key][lab] for lab in labels])
            band = [c for c in ax.collections if isinstance(c, PolyCollection)][k]
            corners = np.asarray(band.get_paths()[0].vertices, dtype=np.float64)
            vertices = {(round(float(x), 6), round(float(y), 3)) for x, y in corners}
            for lab, t in horizon_seconds(V1).items():  # each horizon's interval: its low and high corners
                lo, hi = doc["ci95"][key][lab]
                assert {(round(t, 6), round(lo, 3)), (round(t, 6), round(hi, 3))} <= vertices, (method, key, lab)
    assert [t.get_text() for t in fig.legends[0].texts] == ["cv", "zero"]


def test_a_record_without_intervals_gets_its_line_alone(score_records: dict[str, Path], tmp_path: Path) -> None:
    doc = record(score_records["cv"])
    del doc["ci95"]
    bare = write(tmp_path / "bare.json", doc)
    fig = error_figure(load_records([bare, score_records["zero"]]))
    path_ax = fig.axes[0]
    assert len(path_ax.lines) == 2
    assert len([c for c in path_ax.collections if isinstance(c, PolyCollection)]) == 1  # zero's band only


def test_path_only_records_draw_no_pose_panel(score_records: dict[str, Path], tmp_path: Path) -> None:
    doc = record(score_records["cv"])
    doc["pose_mm"] = None
    fig = error_figure(load_records([write(tmp_path / "paths.json", doc)]))
    assert [a.get_ylabel() for a in fig.axes] == ["path error (mm)"]


def test_per_building_small_multiples(score_records: dict[str, Path]) -> None:
    paths = [score_records["cv"], score_records["zero"]]
    curves = load_records(paths)
    buildings = sorted(record(paths[0])["per_building"])
    assert list(curves.buildings) == buildings
    fig = error_figure(curves, per_building=True)
    assert [a.get_title() for a in fig.axes[::2]] == [f"building {b}" for b in buildings]
    for n, b in enumerate(buildings):
        want = record(paths[1])["per_building"][b]["path_mm"]
        assert np.allclose(fig.axes[2 * n].lines[1].get_ydata(), [want[lab] for lab in horizon_seconds(V1)])


def test_records_of_another_protocol_or_not_records_are_refused(score_records: dict[str, Path], tmp_path: Path) -> None:
    other = write(tmp_path / "paper.json", {**record(score_records["zero"]), "protocol": "paper"})
    with pytest.raises(FigureError, match=r"paper\.json: scored under protocol 'paper', .*cv\.json under 'realim-v1'"):
        load_records([score_records["cv"], other])
    changed = write(tmp_path / "changed.json", {**record(score_records["zero"]), "protocol_sha256": "0" * 64})
    with pytest.raises(FigureError, match=r"another version of its file"):
        load_records([score_records["cv"], changed])
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(FigureError, match=r"broken\.json: not JSON"):
        load_records([broken])
    with pytest.raises(FigureError, match=r"not a score record"):
        load_records([write(tmp_path / "list.json", {"windows": 3})])


def test_a_null_interval_leaves_its_horizon_out_of_the_band(score_records: dict[str, Path], tmp_path: Path) -> None:
    doc = record(score_records["cv"])
    doc["ci95"]["path_mm"]["3.0s"] = None  # what the scorer writes where it has too few blocks for an interval
    fig = error_figure(load_records([write(tmp_path / "partial.json", doc)]))
    band = next(c for c in fig.axes[0].collections if isinstance(c, PolyCollection))
    xs = np.asarray(band.get_paths()[0].vertices, dtype=np.float64)[:, 0]
    assert xs.max() == pytest.approx(2.0) and np.allclose(fig.axes[0].lines[0].get_xdata(), [0.5, 1.0, 1.5, 2.0, 3.0])
