"""`realim view --followahead PRED`: the follow-ahead DP plan of the selected window, drawn as arrows, checked
against an independent call of the planner, and seen in a real browser."""

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from test_viewer_app import connected, points
from test_viewer_browser import MAX_POINTS, near, scene_of

from realim.benchmark.protocol import load_protocol
from realim.cli import cli
from realim.followahead.dp import plan_dp
from realim.followahead.task import TaskParams, TaskSetup, person_yaw, start_pose
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.raw.rig import load_rig
from realim.typing import NDArrayF64
from realim.viewer.app import ViewerApp, ViewerConfig, assign, open_viewer
from realim.viewer.browser import chromium, chromium_available
from realim.viewer.nodes import EXECUTED_RGB, PLAN_RGB
from realim.viewer.probe import node_updates, nodes_added
from realim.viewer.scene import pose_arrows

PROTOCOL = load_protocol("realim-v1")


@pytest.fixture
def app(sim_dataset: Path, test_sequence: str, baseline_files: dict[str, Path],
        free_port: Callable[[], int]) -> Iterator[ViewerApp]:  # fmt: skip
    """A viewer on the test sequence with the cv file overlaid and driving the follow-ahead planner."""
    config = ViewerConfig(path=sim_dataset, sequence=test_sequence, predictions=(baseline_files["zero"],),
                          followahead=baseline_files["cv"], port=free_port(), max_points=MAX_POINTS)  # fmt: skip
    viewer = open_viewer(config)
    yield viewer
    viewer.stop()


def independent_plan(sim_dataset: Path, app: ViewerApp, window: int) -> NDArrayF64:
    """The DP plan at a window's present, from the task's own pieces: the start pose ahead of the person and
    one `plan_dp` call on the cv forecast's stages."""
    fc = app.forecasts
    assert fc is not None
    seq, start = fc.index.locate(np.array([window]))
    track = fc.index.tracks[int(seq[0])]
    setup = TaskSetup.make(load_rig(), open_dataset(sim_dataset).sequence(fc.sequence_ids[int(seq[0])]).grid,
                           TaskParams(), PROTOCOL)  # fmt: skip
    t = int(start[0]) + PROTOCOL.history - 1
    root = track.joints_map[:, ROOT, :2].astype(np.float64)
    yaw_now = float(person_yaw(track.joints_map[t : t + 1], root[t - 1], 0.0)[0])
    pose = start_pose(setup, root[t], yaw_now)
    forecast = fc.files[1].joints[window]  # the cv file, added after the -p file
    stage = setup.lattice.params.stage_frames
    rows = np.arange(stage - 1, PROTOCOL.future, stage)
    yaw = person_yaw(forecast, root[t], yaw_now)[rows]
    plan = plan_dp(setup.lattice, setup.view, setup.free, setup.robot, pose, forecast[rows, ROOT, :2], yaw)
    return plan.poses


def test_the_plan_of_the_selected_window_is_the_planners_drawn_as_arrows(app: ViewerApp, sim_dataset: Path) -> None:
    fc = app.forecasts
    assert fc is not None and [f.label for f in fc.files] == ["zero", "cv"]
    windows = fc.windows_of(app.view.id)
    target = int(windows[len(windows) // 2])
    with connected(app) as probe:
        assert {"/map/followahead", "/map/followahead/plan", "/map/followahead/executed"} <= set(
            nodes_added(probe.messages)
        )
        app.select_window(target)
        probe.receive()
        plan_drawn = points(node_updates(probe.messages, "/map/followahead/plan")[-1])
        executed_drawn = points(node_updates(probe.messages, "/map/followahead/executed")[-1])
    expected = independent_plan(sim_dataset, app, target)
    assert app.plan is not None and app.plan.window == target
    np.testing.assert_allclose(app.plan.plan, expected)
    assert expected.shape == (PROTOCOL.future // 2 + 1, 3)  # the start and 7 stages of 0.4 s
    np.testing.assert_array_equal(plan_drawn, pose_arrows(expected))
    # each arrow's shaft starts at its pose and points along its heading
    shafts = plan_drawn[0::3]
    np.testing.assert_allclose(shafts[:, 0, :2], expected[:, :2], atol=1e-5)
    heading = np.arctan2(shafts[:, 1, 1] - shafts[:, 0, 1], shafts[:, 1, 0] - shafts[:, 0, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - expected[:, 2]))), 0.0, atol=1e-5)
    # the drive starts where the plan does and keeps to the base's speed limit for the window's future
    executed = app.plan.executed
    assert executed.shape == (PROTOCOL.future + 1, 3)
    np.testing.assert_allclose(executed[0], expected[0])
    step_m = np.linalg.norm(np.diff(executed[:, :2], axis=0), axis=1)
    base = load_rig().base
    assert base is not None and step_m.max() <= base.v_max_mps / PROTOCOL.rate_hz + 1e-9
    np.testing.assert_array_equal(executed_drawn, pose_arrows(executed, length_m=0.2))
    assert app.panel.windows is not None and app.panel.windows.followahead is not None
    readout = app.panel.windows.followahead.content
    assert "DP on cv" in readout and f"of {PROTOCOL.future + 1} frames" in readout


def test_the_plan_layer_hides_and_shows_the_arrows(app: ViewerApp) -> None:
    assert app.nodes.plan is not None and app.nodes.plan.group.visible
    box = app.panel.layers[next(layer for layer in app.panel.layers if layer.value == "follow-ahead plan")]
    assign(box, False)
    assert not app.nodes.plan.group.visible
    assign(box, True)
    assert app.nodes.plan.group.visible


def test_without_followahead_there_is_no_plan_layer(sim_dataset: Path, test_sequence: str,
                                                    baseline_files: dict[str, Path],
                                                    free_port: Callable[[], int]) -> None:  # fmt: skip
    viewer = open_viewer(ViewerConfig(path=sim_dataset, sequence=test_sequence, predictions=(baseline_files["cv"],),
                                      port=free_port(), max_points=MAX_POINTS))  # fmt: skip
    try:
        assert viewer.planner is None and viewer.nodes.plan is None
        assert "follow-ahead plan" not in {layer.value for layer in viewer.panel.layers}
    finally:
        viewer.stop()


@pytest.mark.skipif(not chromium_available(), reason="headless Chromium is not installed")
def test_a_browser_shows_the_plan_and_the_drive_as_arrows(app: ViewerApp, tmp_path: Path) -> None:
    fc = app.forecasts
    assert fc is not None
    app.select_window(int(fc.windows_of(app.view.id)[5]))

    def shows_arrows(png: Path) -> bool:
        scene = scene_of(png)
        return bool(near(scene, PLAN_RGB, 30).sum() >= 15 and near(scene, EXECUTED_RGB, 30).sum() >= 15)

    with chromium(width=960, height=600) as page:
        page.open(app.url)
        app.select_window(int(fc.windows_of(app.view.id)[5]))  # again, with the page connected: sent to it live
        page.wait_for(tmp_path / "followahead.png", shows_arrows)  # raises if the arrows never show


def test_a_followahead_file_for_other_windows_is_one_line_and_exit_2(
    other_dataset: Path, baseline_files: dict[str, Path], tmp_path: Path
) -> None:
    for path in (tmp_path / "missing.npz", baseline_files["cv"]):  # the cv file forecasts sim_dataset's windows
        result = CliRunner().invoke(cli, ["view", str(other_dataset), "--followahead", str(path)])
        assert result.exit_code == 2, result.output
        assert result.stderr.count("\n") == 1 and str(path) in result.stderr and "Traceback" not in result.output
