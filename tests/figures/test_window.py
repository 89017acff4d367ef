"""Window figures: the colours land where the hand-made window's history, forecasts and truth are; worst windows
are the ones with the largest errors; bad input is refused in one line."""

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from figures.figure_cases import ROBOT_OFFSET_M, SPEED_MPS, V1, WALL_Y_M, sideways_prediction
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import imread
from mpl_toolkits.mplot3d import Axes3D

from realim.benchmark.prediction import write_prediction
from realim.benchmark.score import load_truth
from realim.errors import SubmissionError
from realim.figures.style import PNG_DPI, FigureError, save_figure
from realim.figures.window import RankBy, WindowView, load_windows, window_figure
from realim.format.dataset import open_dataset
from realim.format.skeleton import DRAW_BONES
from realim.io import read_json, read_npz, write_json
from realim.palette import (
    FREE_SHADE,
    HISTORY_RGB,
    OCCUPIED_SHADE,
    REAR_CAMERA_RGB,
    ROBOT_RGB,
    TRUTH_RGB,
    prediction_rgb,
)

WINDOW = "line_f1_seq1.30"  # present: grid frame 44, 8.8 s into the walk, root at map x = 8.8 m


def line_views(dataset: Path, predictions: dict[str, Path], **kwargs: object) -> tuple[WindowView, ...]:
    return load_windows(open_dataset(dataset), [predictions["left"], predictions["right"]], split="default",
                        set_name="test", protocol=V1, **kwargs)  # type: ignore[arg-type]  # fmt: skip


def render(fig: Figure, out: Path) -> np.ndarray:
    """The figure as a PNG file, read back: (H, W, 3) uint8."""
    save_figure(fig, out)
    rgba = imread(out)
    return np.round(rgba[..., :3] * 255.0).astype(np.int64)


def pixel(fig: Figure, ax: Axes, image: np.ndarray, xy: tuple[float, float]) -> np.ndarray:
    """The PNG's (3,) RGB at data coordinates of an axes (matplotlib's display origin is the bottom left)."""
    x, y = ax.transData.transform(xy) * PNG_DPI / fig.dpi
    return image[image.shape[0] - 1 - round(y), round(x)]


def assert_color(actual: np.ndarray, expected: tuple[float, ...], tol: float = 12.0) -> None:
    assert np.abs(actual - np.asarray(expected)).max() <= tol, (actual.tolist(), expected)


def test_history_green_forecasts_red_truth_blue_at_their_coordinates(
    line_dataset: Path, line_predictions: dict[str, Path], tmp_path: Path
) -> None:
    """The walk goes along actor +x: history on the negative x axis, truth on the positive one; 'left' leaves
    along +y, 'right' along -y; a wall 3.5 m to the right; the robot 2 m ahead and 2 m right, looking back."""
    views = line_views(line_dataset, line_predictions, window_ids=(WINDOW,))
    fig = window_figure(views, V1)
    image = render(fig, tmp_path / "window.png")
    ax = fig.axes[0]
    assert_color(pixel(fig, ax, image, (-1.5, 0.0)), HISTORY_RGB)
    assert_color(pixel(fig, ax, image, (2.5, 0.0)), TRUTH_RGB)
    assert_color(pixel(fig, ax, image, (0.0, 1.5)), prediction_rgb(0))
    assert_color(pixel(fig, ax, image, (0.0, 2.9)), prediction_rgb(0))
    assert_color(pixel(fig, ax, image, (0.0, -1.5)), prediction_rgb(1))
    assert_color(pixel(fig, ax, image, ROBOT_OFFSET_M), ROBOT_RGB)
    # the map: free cells light, the wall's cells (occupied in every height voxel of the band) dark
    assert_color(pixel(fig, ax, image, (-2.0, 2.0)), (FREE_SHADE,) * 3)
    assert_color(pixel(fig, ax, image, (-2.0, WALL_Y_M)), (OCCUPIED_SHADE,) * 3)
    # the rear camera's 90 deg cone opens from the robot back towards the person, drawn translucent over the map
    in_cone = 0.18 * np.asarray(REAR_CAMERA_RGB) + 0.82 * FREE_SHADE
    assert_color(pixel(fig, ax, image, (1.0, -2.0)), tuple(in_cone), tol=4.0)
    assert_color(pixel(fig, ax, image, (1.0, 1.0)), (FREE_SHADE,) * 3)


def test_the_legend_lists_the_methods_in_the_figure_and_in_the_svg(
    line_dataset: Path, line_predictions: dict[str, Path], tmp_path: Path
) -> None:
    fig = window_figure(line_views(line_dataset, line_predictions, window_ids=(WINDOW,)), V1)
    labels = [t.get_text() for t in fig.legends[0].texts]
    assert labels == ["history", "ground truth", "left", "right", "robot", "rear camera"]
    save_figure(fig, tmp_path / "window.svg")
    svg = (tmp_path / "window.svg").read_text()
    assert all(f"<!-- {label} -->" in svg for label in labels)  # text as outlines, each labelled by a comment


def test_a_crop_of_the_global_map_is_drawn_in_the_map_frame(
    line_dataset: Path, line_predictions: dict[str, Path], tmp_path: Path
) -> None:
    fig = window_figure(line_views(line_dataset, line_predictions, window_ids=(WINDOW,)), V1, extent_m=5.0)
    image = render(fig, tmp_path / "crop.png")
    ax = fig.axes[0]
    present_x = SPEED_MPS * 8.8
    assert ax.get_xlim() == pytest.approx((present_x - 5.0, present_x + 5.0))
    assert ax.get_ylim() == pytest.approx((-5.0, 5.0))
    assert_color(pixel(fig, ax, image, (present_x - 1.5, 0.0)), HISTORY_RGB)
    assert_color(pixel(fig, ax, image, (present_x + 2.5, 0.0)), TRUTH_RGB)
    assert_color(pixel(fig, ax, image, (present_x - 3.0, WALL_Y_M + 0.05)), (OCCUPIED_SHADE,) * 3)
    assert_color(pixel(fig, ax, image, (present_x - 3.0, -4.5)), (FREE_SHADE,) * 3)  # beyond the wall, still free


def test_the_pose_panel_shows_the_skeletons_at_the_chosen_horizons(
    line_dataset: Path, line_predictions: dict[str, Path]
) -> None:
    fig = window_figure(line_views(line_dataset, line_predictions, window_ids=(WINDOW,)), V1, pose_s=(1.0, 3.0))
    ax3 = [a for a in fig.axes if isinstance(a, Axes3D)]
    assert len(ax3) == 1
    assert sorted(t.get_text() for t in ax3[0].texts) == ["1 s", "3 s"]
    # 1 observed + 2 horizons x (truth + 2 forecasts) skeletons, each its bones and its root marker
    assert len(ax3[0].lines) == 7 * (len(DRAW_BONES) + 1)


def worst_apart(ids: np.ndarray, errors: np.ndarray, count: int) -> list[int]:
    """The worst windows, each of another sequence than the worse ones or 30 frames (a window) from them."""
    picked: list[int] = []
    for i in sorted(range(errors.size), key=lambda i: -errors[i]):
        seq, start = str(ids[i]).rsplit(".", 1)
        if all(str(ids[j]).rsplit(".", 1)[0] != seq or abs(int(ids[j].rsplit(".", 1)[1]) - int(start)) >= 30
               for j in picked):  # fmt: skip
            picked.append(i)
    return picked[:count]


def test_worst_windows_are_the_ones_with_the_largest_errors(
    sim_dataset: Path, sim_predictions: dict[str, Path]
) -> None:
    ds = open_dataset(sim_dataset)
    truth = load_truth(ds, "default", "test", V1)
    pred = read_npz(sim_predictions["cv"])["joints"].astype(np.float64)  # rows in window order, as predict writes
    ids = truth.index.window_ids()
    future = truth.future.astype(np.float64)
    # independent of realim.benchmark.metrics: mean over the 15 frames (mean3s) of the planar root error, and of
    # the root-relative joint error over the 17 non-root joints
    path_mm = np.linalg.norm(pred[:, :, 17, :2] - future[:, :, 17, :2], axis=-1).mean(1) * 1000.0
    rel = (pred[:, :, :17] - pred[:, :, 17:]) - (future[:, :, :17] - future[:, :, 17:])
    pose_mm = np.linalg.norm(rel, axis=-1).mean(-1).mean(-1) * 1000.0
    for by, errors in ((RankBy.PATH, path_mm), (RankBy.POSE, pose_mm)):
        views = load_windows(ds, [sim_predictions["cv"]], split="default", set_name="test", protocol=V1, worst=3,
                             by=by)  # fmt: skip
        expected = worst_apart(ids, errors, 3)
        assert [v.window_id for v in views] == ids[expected].tolist()
        assert [v.title for v in views] == [f"{ids[i]}\ncv {by} error mean3s: {errors[i]:.0f} mm" for i in expected]
    fig = window_figure(load_windows(ds, [sim_predictions["cv"], sim_predictions["zero"]], split="default",
                                     set_name="test", protocol=V1, window_ids=(str(ids[0]),), worst=4), V1)  # fmt: skip
    maps = [a for a in fig.axes if a.get_xlabel() == "actor x (m)"]
    assert len(maps) == 5 and [t.get_text() for t in fig.legends[0].texts][2:4] == ["cv", "zero"]


def test_bad_requests_are_refused_in_one_line(
    line_dataset: Path, line_predictions: dict[str, Path], sim_dataset: Path, tmp_path: Path
) -> None:
    with pytest.raises(FigureError, match=r"window 'line_f1_seq1\.999' is not in split 'default' set 'test' under "
                                          r"realim-v1 \(71 windows, e\.g\. 'line_f1_seq1\.0'\)"):  # fmt: skip
        line_views(line_dataset, line_predictions, window_ids=("line_f1_seq1.999",))
    with pytest.raises(FigureError, match="no window chosen"):
        line_views(line_dataset, line_predictions)
    views = line_views(line_dataset, line_predictions, window_ids=(WINDOW,))
    with pytest.raises(FigureError, match=r"--pose 4: realim-v1 forecasts 0\.2 s to 3 s ahead"):
        window_figure(views, V1, pose_s=(1.0, 4.0))
    with pytest.raises(SubmissionError, match=r"left\.npz: \d+ window ids are"):
        load_windows(open_dataset(sim_dataset), [line_predictions["left"]], split="default", set_name="test",
                     protocol=V1, window_ids=("x",))  # fmt: skip
    # the same windows under another dataset's name: the ids match, the dataset does not
    renamed = tmp_path / "renamed"
    shutil.copytree(line_dataset, renamed)
    manifest = read_json(renamed / "dataset.json")
    (renamed / "dataset.json").unlink()
    write_json(renamed / "dataset.json", {**manifest, "name": "another-walk"})
    with pytest.raises(FigureError, match=r"left\.npz: made for dataset 'line-walk' 1\.0\.0, plotting 'another-walk'"):
        line_views(renamed, line_predictions, window_ids=(WINDOW,))


def test_a_path_only_file_cannot_rank_by_pose(line_dataset: Path, tmp_path: Path) -> None:
    pred = sideways_prediction(line_dataset, 1.0, "paths")
    joints = np.full_like(pred.joints, np.nan)
    joints[:, :, 17] = pred.joints[:, :, 17]
    write_prediction(tmp_path / "paths.npz", replace(pred, joints=joints))
    ds = open_dataset(line_dataset)
    with pytest.raises(FigureError, match=r"method 'paths' forecasts paths only; rank its windows with --by path"):
        load_windows(ds, [tmp_path / "paths.npz"], split="default", set_name="test", protocol=V1, worst=2,
                     by=RankBy.POSE)  # fmt: skip
    views = load_windows(ds, [tmp_path / "paths.npz"], split="default", set_name="test", protocol=V1, worst=2)
    fig = window_figure(views, V1, pose_s=(1.0,))  # the forecast's root alone in the 3D panel, no limbs
    ax3 = next(a for a in fig.axes if isinstance(a, Axes3D))
    assert len(ax3.lines) == 2 * (len(DRAW_BONES) + 1) + 1
