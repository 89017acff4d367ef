"""Window figures of format v1.1 sequences without a cloud or a robot (`realim import tracks`): the occupancy map
and the paths are drawn, the paths where the truth is, the wall where the map has it."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from figures.test_window import assert_color, pixel, render
from matplotlib.image import imread

from realim.benchmark.protocol import MapSource, load_protocol
from realim.cli import cli
from realim.figures.window import load_windows, window_figure
from realim.format.dataset import open_dataset
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid, write_map
from realim.palette import FREE_SHADE, HISTORY_RGB, OCCUPIED_SHADE, TRUTH_RGB, prediction_rgb

RATE_HZ = 10.0
SPEED_MPS = 1.0  # along map +x on y = 0, from x = 0 at t = 0
WALL_Y_M = (1.5, 1.6)  # a wall along x, 1.5 m to the person's left
SEQ = "hall_p"


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def tracks(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A dataset imported from a track file (no robot, no cloud) with a map_server map, and the set holding it."""
    folder = tmp_path_factory.mktemp("cloudless")
    t = np.arange(round(30 * RATE_HZ)) / RATE_HZ
    (folder / "hall.txt").write_text("".join(f"{s:.2f} p {SPEED_MPS * s:.4f} 0.0\n" for s in t), encoding="utf-8")
    data = np.full((60, 400), FREE, dtype=np.int8)  # 0.1 m cells: x -5..35 m, y -3..3 m
    data[45, :] = OCCUPIED  # y 1.5..1.6 m
    write_map(OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(-5.0, -3.0)), folder / "hall.yaml")
    out = folder / "hall"
    result = invoke("import", "tracks", folder / "hall.txt", "--map", folder / "hall.yaml", "-o", out)
    assert result.exit_code == 0, result.output
    (set_name,) = [name for name, ids in open_dataset(out).split("default").sets.items() if ids]
    return out, set_name


def test_a_cloud_protocol_draws_the_local_map_from_the_occupancy_map(tracks: tuple[Path, str], tmp_path: Path) -> None:
    dataset, set_name = tracks
    v1 = load_protocol("realim-v1")  # local maps from the cloud, which the sequence lacks
    (view,) = load_windows(open_dataset(dataset), [], split="default", set_name=set_name, protocol=v1,
                           window_ids=(f"{SEQ}.50",))  # fmt: skip
    assert view.local_map_from is MapSource.GRID and view.T_map_base is None and view.camera is None
    # present: grid frame 64 at 5 Hz, root at map x = 12.8 m; the actor frame looks along +x
    np.testing.assert_allclose(view.T_map_actor[:2, 3], (12.8, 0.0), atol=1e-5)
    fig = window_figure((view,), v1)
    image = render(fig, tmp_path / "window.png")
    ax = fig.axes[0]
    assert ax.get_title() == f"{SEQ}.50\nlocal map from the occupancy map (no cloud)"
    assert [t.get_text() for t in fig.legends[0].texts] == ["history", "ground truth"]  # no robot, no camera
    assert_color(pixel(fig, ax, image, (-1.5, 0.0)), HISTORY_RGB)
    assert_color(pixel(fig, ax, image, (2.0, 0.0)), TRUTH_RGB)
    assert_color(pixel(fig, ax, image, (-2.0, 1.5)), (OCCUPIED_SHADE,) * 3)  # the 0.2 m local cell holding the wall
    assert_color(pixel(fig, ax, image, (-2.0, -1.5)), (FREE_SHADE,) * 3)
    assert window_figure((view,), v1, extent_m=4.0).axes[0].get_title() == f"{SEQ}.50"  # a crop is the map itself


def test_a_crop_of_the_map_shows_the_paths_where_the_truth_is(tracks: tuple[Path, str], tmp_path: Path) -> None:
    dataset, set_name = tracks
    protocol = load_protocol("eth-ucy")  # 2.5 Hz, 8 + 12, local maps from the grid
    (view,) = load_windows(open_dataset(dataset), [], split="default", set_name=set_name, protocol=protocol,
                           window_ids=(f"{SEQ}.20",))  # fmt: skip
    present_x = (20 + protocol.history - 1) / protocol.rate_hz * SPEED_MPS  # 10.8 m
    truth_x = view.truth_map[:, 17, 0]
    np.testing.assert_allclose(truth_x, present_x + SPEED_MPS * np.arange(1, 13) / protocol.rate_hz, atol=1e-4)
    fig = window_figure((view,), protocol, extent_m=4.0)
    image = render(fig, tmp_path / "crop.png")
    ax = fig.axes[0]
    assert ax.get_title() == f"{SEQ}.20"  # the protocol's own map source: nothing to say
    assert_color(pixel(fig, ax, image, (present_x - 1.5, 0.0)), HISTORY_RGB)
    assert_color(pixel(fig, ax, image, (present_x + 2.5, 0.0)), TRUTH_RGB)
    assert_color(pixel(fig, ax, image, (present_x - 3.0, float(np.mean(WALL_Y_M)))), (OCCUPIED_SHADE,) * 3)
    assert_color(pixel(fig, ax, image, (present_x - 3.0, -1.5)), (FREE_SHADE,) * 3)


def test_realim_plot_window_writes_the_figure_of_an_imported_dataset(tracks: tuple[Path, str], tmp_path: Path) -> None:
    dataset, set_name = tracks
    common = ("--split", "default", "--set", set_name, "--protocol", "eth-ucy")
    pred = tmp_path / "cv.npz"
    assert invoke("predict", "--method", "cv", "--dataset", dataset, *common, "-o", pred).exit_code == 0
    out = tmp_path / "window.png"
    result = invoke("plot", "window", dataset, "-p", pred, "--window", f"{SEQ}.20", *common, "-o", out)
    assert result.exit_code == 0, result.output
    image = np.round(imread(out)[..., :3] * 255.0)
    for rgb in (HISTORY_RGB, prediction_rgb(0)):  # the history, and the forecast drawn over the truth it equals
        assert (np.abs(image - np.asarray(rgb)).max(-1) <= 12).sum() > 50
