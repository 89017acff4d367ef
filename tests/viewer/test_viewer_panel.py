from pathlib import Path

import numpy as np

from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.viewer.forecasts import Metric, load_forecasts
from realim.viewer.nodes import skeleton_frames
from realim.viewer.panel import info_markdown, parse_sort, sort_options, window_option
from realim.viewer.source import load_view


def test_every_sort_option_names_its_file_and_metric(sim_dataset: Path, baseline_files: dict[str, Path]) -> None:
    ds = open_dataset(sim_dataset)
    fc = load_forecasts(
        ds,
        [baseline_files["cv"], baseline_files["zero"]],
        split="default",
        set_name="test",
        protocol=load_protocol("realim-v1"),
    )
    options = sort_options(fc)
    assert options[0] == "time" and parse_sort(fc, "time") is None
    assert [parse_sort(fc, o) for o in options[1:]] == [
        (0, Metric.PATH),
        (0, Metric.POSE),
        (1, Metric.PATH),
        (1, Metric.POSE),
    ]
    w = int(fc.windows_of(fc.sequence_ids[0])[2])
    t0 = float(fc.present_s[w]) - 7.2
    line = window_option(fc, w, t0, (1, Metric.PATH))
    assert line == f"{fc.window_ids[w]} @ 7.2 s · path {fc.files[1].path_mm[w, -1]:.0f} mm"
    assert window_option(fc, w, t0, None) == f"{fc.window_ids[w]} @ 7.2 s"


def test_the_summary_names_sequence_cloud_and_origin(sim_dataset: Path) -> None:
    view = load_view(sim_dataset / open_dataset(sim_dataset).sequence_ids[0])
    text = info_markdown(view)
    assert view.id in text and f"{len(view.cloud.points_map):,} points" in text and "Sim-IM rig" not in text


def test_forecast_skeletons_are_drawn_once_a_second_ending_at_the_last_frame() -> None:
    assert skeleton_frames(15, 5.0) == (4, 9, 14)
    assert skeleton_frames(12, 2.5) == (1, 3, 5, 7, 9, 11)
    assert np.array_equal(skeleton_frames(3, 30.0), (2,))
