"""Hand-made worlds: a straight corridor every controller manages, a junction only foresight manages."""

import numpy as np
import pytest
from followahead_worlds import floor, walk

from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import ResampledTrack
from realim.followahead.robot import unicycle_arc
from realim.followahead.task import Controller, Drive, Episode, TaskParams, TaskSetup, drive_episode
from realim.format.maps import OccupancyGrid
from realim.models.baselines import constant_velocity
from realim.raw.rig import load_rig

PROTOCOL = load_protocol("realim-v1")
H, F = PROTOCOL.history, PROTOCOL.future


def run_all(grid: OccupancyGrid, track: ResampledTrack) -> tuple[TaskSetup, dict[Controller, Drive]]:
    """Every controller over the whole walk (every frame with a full window), the DP + forecast on cv."""
    setup = TaskSetup.make(load_rig(), grid, TaskParams(), PROTOCOL)
    starts = np.arange(track.t.size - H - F + 1)
    episode = Episode(frames=starts + H - 1, windows=starts)
    history = track.joints_map[starts[:, None] + np.arange(H)]
    cv = constant_velocity(history, F)
    return setup, {c: drive_episode(setup, c, track, episode, cv) for c in Controller}


@pytest.fixture(scope="module")
def corridor() -> tuple[TaskSetup, dict[Controller, Drive]]:
    grid = floor((30.0, 6.0), [(0.5, 2.0, 29.5, 4.0)])  # a 2 m corridor along x
    return run_all(grid, walk([(2.0, 3.0), (22.0, 3.0)], 1.2, PROTOCOL.rate_hz))


@pytest.fixture(scope="module")
def junction() -> tuple[TaskSetup, dict[Controller, Drive]]:
    # a 3 m corridor along x with a 3 m side corridor turning left (+y) at x = 13.5..16.5; the person turns into it
    grid = floor((24.0, 22.0), [(0.5, 3.5, 23.5, 6.5), (13.5, 3.5, 16.5, 21.5)])
    return run_all(grid, walk([(2.0, 5.0), (15.0, 5.0), (15.0, 20.0)], 1.2, PROTOCOL.rate_hz))


def test_in_a_straight_corridor_every_controller_keeps_the_person_in_view(
    corridor: tuple[TaskSetup, dict[Controller, Drive]],
) -> None:
    _, drives = corridor
    for controller, drive in drives.items():
        assert drive.figures.detected.mean() > 0.95, controller
        assert drive.figures.area.mean() > 0.1, controller


def test_at_a_junction_foresight_keeps_the_person_longer_and_a_cv_forecast_sits_between(
    junction: tuple[TaskSetup, dict[Controller, Drive]],
) -> None:
    _, drives = junction
    truth, cv, myopic = (drives[c].figures for c in (Controller.DP_TRUTH, Controller.DP_FORECAST, Controller.MYOPIC))
    # the myopic robot runs on past the junction and loses the person round the corner for seconds
    assert truth.detected.mean() > myopic.detected.mean() + 0.15
    assert myopic.detected.mean() < cv.detected.mean() < truth.detected.mean()
    assert myopic.area.mean() < cv.area.mean() < truth.area.mean()
    # the portrait camera's 43 deg across loses anyone turning a corner behind the robot for a moment
    assert truth.detected.mean() > 0.7


@pytest.mark.parametrize("world", ["corridor", "junction"])
def test_the_driven_trajectory_is_a_unicycle_within_the_limits_and_never_touches_a_wall(
    world: str, request: pytest.FixtureRequest
) -> None:
    setup, drives = request.getfixturevalue(world)
    robot, grid = setup.robot, setup.view.grid
    rows, cols = np.nonzero(grid.occupied)
    walls = np.stack([(cols + 0.5) * grid.resolution_m, (rows + 0.5) * grid.resolution_m], axis=-1)
    for controller, drive in drives.items():
        v, w = drive.commands[:, 0], drive.commands[:, 1]
        assert (v >= 0).all() and (v <= robot.v_max_mps + 1e-9).all(), controller
        assert (np.abs(w) <= robot.w_max_rad_s + 1e-9).all(), controller
        arcs = []
        for i in range(len(drive.commands)):  # each step is the exact arc of its command
            arc = unicycle_arc(drive.poses[i], v[i], w[i], setup.frame_dt_s, 8)
            assert arc[-1] == pytest.approx(drive.poses[i + 1], abs=1e-9), (controller, i)
            arcs.append(arc[:, :2])
        pts = np.concatenate([drive.poses[:, :2], *arcs])
        gap = np.maximum(np.abs(pts[:, None] - walls[None]) - 0.5 * grid.resolution_m, 0.0)
        assert np.linalg.norm(gap, axis=-1).min() > robot.footprint_radius_m, controller


def test_a_path_only_forecast_steers_by_the_direction_of_motion(
    corridor: tuple[TaskSetup, dict[Controller, Drive]],
) -> None:
    setup, drives = corridor
    track = walk([(2.0, 3.0), (22.0, 3.0)], 1.2, PROTOCOL.rate_hz)
    starts = np.arange(track.t.size - H - F + 1)
    cv = constant_velocity(track.joints_map[starts[:, None] + np.arange(H)], F)
    cv[:, :, :17] = np.nan  # roots only, as path-only prediction files carry
    episode = Episode(frames=starts + H - 1, windows=starts)
    path_only = drive_episode(setup, Controller.DP_FORECAST, track, episode, cv)
    assert path_only.figures.detected.mean() > 0.95
    full = drives[Controller.DP_FORECAST].figures  # walking straight, facing where they go: the same view
    assert path_only.figures.area.mean() == pytest.approx(full.area.mean(), rel=0.05)
