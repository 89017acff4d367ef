"""The vectorised DP against a brute-force one, and its lattice against the robot's limits."""

import math

import numpy as np
import pytest
from followahead_worlds import floor

from realim.followahead.dp import DPParams, _best_next, _blocked_moves, build_lattice, plan_dp
from realim.followahead.robot import FreeSpace, RobotModel
from realim.followahead.view import ViewModel
from realim.raw.rig import load_rig

RIG = load_rig()
ROBOT = RobotModel.from_rig(RIG)


def test_every_lattice_move_is_within_the_robots_limits() -> None:
    view = ViewModel(RIG.rear.mounted, floor((10.0, 10.0), [(0.5, 0.5, 9.5, 9.5)]))
    lat = build_lattice(DPParams(), ROBOT, view, 0.2)
    assert lat.dt_stage_s == pytest.approx(0.4)
    assert lat.n_max * 0.2 / lat.dt_stage_s <= ROBOT.v_max_mps  # 4 cells of 0.2 m in 0.4 s: 2 m/s
    assert lat.dk_max * (2 * math.pi / 24) / lat.dt_stage_s <= ROBOT.w_max_rad_s  # 2 bins of 15 deg: 1.31 rad/s
    assert (lat.n_max, lat.dk_max, lat.side) == (4, 2, 41)


def test_the_shifted_value_update_equals_a_brute_force_minimum() -> None:
    """Small lattice, random values and walls: every state's best next value, by looping over every move."""
    grid = floor((4.0, 4.0), [(0.3, 0.3, 3.7, 3.7)])
    grid.data[30:50, 38:42] = 100  # a wall through the middle
    view = ViewModel(RIG.rear.mounted, grid)
    params = DPParams(half_cells=5, yaw_bins=8)
    lat = build_lattice(params, ROBOT, view, 0.2)
    clear = FreeSpace(grid, 0.3).clear(np.array([2.0, 2.0]) + lat.offsets_m)
    assert not clear.all() and clear.any()
    blocked = _blocked_moves(lat, clear)
    value = np.random.default_rng(1).uniform(0, 10, (8, lat.side, lat.side)).astype(np.float32)
    fast = _best_next(lat, value, blocked)
    slow = np.full_like(value, np.inf)
    for k in range(8):
        for i in range(lat.side):
            for j in range(lat.side):
                for dk in range(-lat.dk_max, lat.dk_max + 1):
                    k2 = (k + dk) % 8
                    for n in range(lat.n_max + 1):
                        path = [(i + int(lat.shifts[k2, m, 0]), j + int(lat.shifts[k2, m, 1])) for m in range(n + 1)]
                        inside = all(0 <= a < lat.side and 0 <= b < lat.side for a, b in path)
                        if inside and all(clear[a, b] for a, b in path[1:]):
                            slow[k, i, j] = min(slow[k, i, j], value[k2, path[-1][0], path[-1][1]])
    np.testing.assert_array_equal(fast, slow)


def test_the_plan_drives_ahead_of_a_person_walking_along_an_open_hall() -> None:
    grid = floor((30.0, 12.0), [(0.5, 0.5, 29.5, 11.5)])
    view = ViewModel(RIG.rear.mounted, grid)
    lat = build_lattice(DPParams(), ROBOT, view, 0.2)
    free = FreeSpace(grid, ROBOT.footprint_radius_m)
    t = np.arange(1, 8) * 0.4
    person = np.stack([5.0 + 1.2 * t, np.full(7, 6.0)], axis=-1)  # walking +x at 1.2 m/s from (5, 6)
    plan = plan_dp(lat, view, free, ROBOT, np.array([7.0, 6.0, 0.0]), person, np.zeros(7))
    assert 0.5 <= plan.v_mps <= ROBOT.v_max_mps and abs(plan.w_rad_s) < 0.5
    heading = np.stack([np.cos(plan.poses[1:, 2]), np.sin(plan.poses[1:, 2])], -1)
    cams = plan.poses[1:, :2] + view.mount_xy_m[0] * heading  # the camera sits 0.25 m behind the base centre
    ahead = cams[:, 0] - person[:, 0]
    assert (ahead > 1.2).all() and (ahead < 2.6).all()  # ahead, about the head-to-foot distance
    assert np.abs(cams[:, 1] - 6.0).max() < 0.45  # and in line with them
