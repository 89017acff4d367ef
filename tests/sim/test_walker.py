import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from realim.errors import SimError
from realim.format.maps import OccupancyGrid
from realim.geometry import wrap_angle
from realim.sim.planner import demo_floor
from realim.sim.walker import StyleCode, Walk, WalkerParams, simulate_walk, smooth_noise, stationary

RATE_HZ = 30.0
# Junction centres and the hall centre of the demo floor (and a point by the pillar).
GOALS_XY_M = np.array([[6.0, 9.0], [14.0, 9.0], [14.0, 15.0], [28.0, 11.5], [26.0, 6.0]])


@pytest.fixture(scope="module")
def floor() -> OccupancyGrid:
    return demo_floor()


@pytest.fixture(scope="module")
def walk(floor: OccupancyGrid) -> Walk:
    """Two minutes with every behaviour likely to show up: pauses, U-turns, crab and varying-speed segments."""
    params = WalkerParams(pause_prob=0.4, uturn_prob=0.3, crab_prob=0.3, varying_prob=0.3)
    return simulate_walk(floor, 120.0, np.random.default_rng(7), params=params)


def _velocity(walk: Walk) -> np.ndarray:
    """(N-1, 2) finite-difference velocity between frames, m/s."""
    return np.diff(walk.root_xy_m, axis=0) * walk.rate_hz


def _runs(mask: np.ndarray) -> list[tuple[slice, ...]]:
    labels, n = ndimage.label(mask)
    return list(ndimage.find_objects(labels)[:n]) if n else []


def test_walk_record_is_uniform_in_time(walk: Walk) -> None:
    n = round(120.0 * RATE_HZ)
    assert walk.t_s.shape == (n,) and walk.root_xy_m.shape == (n, 2) and walk.style.dtype == np.uint8
    assert np.allclose(np.diff(walk.t_s), 1.0 / RATE_HZ) and walk.t_s[0] == 0.0
    assert set(np.unique(walk.style)) <= {int(s) for s in StyleCode}


def test_root_stays_on_free_cells_clear_of_walls(floor: OccupancyGrid, walk: Walk) -> None:
    assert floor.free[tuple(floor.cell_of(walk.root_xy_m).T)].all()
    clearance = floor.clearance_at(walk.root_xy_m)
    assert clearance.min() >= 0.25, f"closest approach to a wall {clearance.min():.3f} m"


def test_speed_limits(walk: Walk) -> None:
    speed = np.linalg.norm(_velocity(walk), axis=1)
    assert speed.max() <= 2.5
    # Cruising speeds are drawn in [0.6, 1.8] m/s; linear interpolation between path samples adds a little.
    assert speed.max() <= WalkerParams().speed_varying_mps[1] + 0.02
    assert speed.max() > 1.2  # and the walker does get going


def test_acceleration_is_limited(walk: Walk) -> None:
    speed = np.linalg.norm(_velocity(walk), axis=1)
    along = np.diff(speed) * walk.rate_hz  # rate of change of speed
    p = WalkerParams()
    assert np.abs(along).max() <= p.accel_mps2 + 0.3
    # Whole acceleration vector, smoothed over 0.2 s against frame-level interpolation ripple.
    acc = ndimage.uniform_filter1d(np.diff(_velocity(walk), axis=0) * walk.rate_hz, 6, axis=0)
    assert np.linalg.norm(acc, axis=1).max() <= math.hypot(p.accel_mps2, p.lateral_accel_mps2) + 0.3


def test_torso_yaw_is_continuous_and_rate_limited(walk: Walk) -> None:
    rate = np.abs(wrap_angle(np.diff(walk.torso_yaw_rad))) * walk.rate_hz
    assert rate.max() <= WalkerParams().yaw_rate_rad_s * 1.05


def test_pauses_stand_still_for_the_drawn_time(floor: OccupancyGrid) -> None:
    params = WalkerParams(pause_prob=1.0, uturn_prob=0.0)
    walk = simulate_walk(floor, 90.0, np.random.default_rng(1), params=params)
    still = [r for r in _runs(stationary(walk)) if r[0].stop - r[0].start > RATE_HZ]
    assert len(still) >= 4
    longest_s = max(r[0].stop - r[0].start for r in still) / RATE_HZ
    # A pause lasts 1-4 s, longer only to turn on the spot (at most pi at two thirds of the yaw-rate limit).
    assert longest_s <= params.pause_s[1] + math.pi / (2 / 3 * params.yaw_rate_rad_s) + 0.5
    no_pause = simulate_walk(floor, 90.0, np.random.default_rng(1), params=replace(params, pause_prob=0.0))
    # Without pauses the walker stops only to turn back on the spot: under 2.6 s (turn, margin, slowing).
    assert max(r[0].stop - r[0].start for r in _runs(stationary(no_pause))) < 2.6 * RATE_HZ


def test_crab_walking_turns_the_torso_off_the_direction_of_motion(walk: Walk) -> None:
    vel = _velocity(walk)
    moving = np.linalg.norm(vel, axis=1) > 0.3
    off = np.abs(wrap_angle(walk.torso_yaw_rad[1:] - np.arctan2(vel[:, 1], vel[:, 0])))
    crab = (walk.style[1:] == StyleCode.CRAB) & moving
    assert crab.sum() > 5 * RATE_HZ
    assert off[crab].min() > math.radians(40) and off[crab].max() < math.radians(92)
    # Away from crab segments (and their 1.6 s turns in and out), the torso faces the way it walks.
    near_crab = ndimage.binary_dilation(walk.style == StyleCode.CRAB, iterations=int(1.7 * RATE_HZ))[1:]
    normal = moving & ~near_crab
    assert np.degrees(np.percentile(off[normal], 99)) < 5.0


def test_varying_speed_segments_change_speed(walk: Walk) -> None:
    speed = np.linalg.norm(_velocity(walk), axis=1)
    varying = (walk.style[1:] == StyleCode.VARYING_SPEED) & (speed > 0.3)
    assert varying.sum() > 10 * RATE_HZ
    assert np.ptp(np.percentile(speed[varying], [10, 90])) > 0.4


def test_head_looks_around_within_its_limit(walk: Walk) -> None:
    head = walk.head_yaw_rad
    assert np.abs(head).max() <= WalkerParams().head_yaw_max_rad
    assert np.degrees(head.std()) > 8.0 and np.degrees(np.abs(head).max()) > 40.0  # sways and glances
    assert np.abs(np.diff(head)).max() < 0.2  # smooth: under 6 rad/s


def _reversal_points(walk: Walk) -> np.ndarray:
    """(E, 2) points where the path turns back: its direction 0.75 m before and after differs by > 150 deg."""
    step = np.linalg.norm(np.diff(walk.root_xy_m, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    keep = np.concatenate([[True], step > 1e-9])
    grid_s = np.arange(0.0, s[-1], 0.05)
    xy = np.stack([np.interp(grid_s, s[keep], walk.root_xy_m[keep, i]) for i in (0, 1)], axis=-1)
    yaw = np.arctan2(*np.diff(xy, axis=0).T[::-1])
    turned = np.abs(wrap_angle(yaw[30:] - yaw[:-30])) > math.radians(150)
    return np.array([xy[(r[0].start + r[0].stop) // 2 + 15] for r in _runs(turned)]).reshape(-1, 2)


def test_uturns_turn_back_where_there_is_room(floor: OccupancyGrid) -> None:
    params = WalkerParams(uturn_prob=1.0, pause_prob=0.0, crab_prob=0.0)
    turning = simulate_walk(floor, 120.0, np.random.default_rng(2), params=params)
    straight = simulate_walk(floor, 120.0, np.random.default_rng(2), params=replace(params, uturn_prob=0.0))
    tips = _reversal_points(turning)
    # Goals reached at a hall's end force some turns back; cut-short legs add more.
    assert len(tips) >= len(_reversal_points(straight)) + 2
    assert floor.clearance_at(tips).min() > 0.7  # goals and cut points have >= 1 m of room (arcs bulge aside)


def test_same_seed_same_walk_and_different_seeds_differ(floor: OccupancyGrid) -> None:
    a = simulate_walk(floor, 30.0, np.random.default_rng(11))
    b = simulate_walk(floor, 30.0, np.random.default_rng(11))
    c = simulate_walk(floor, 30.0, np.random.default_rng(12))
    for name in ("t_s", "root_xy_m", "torso_yaw_rad", "head_yaw_rad", "style"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.root_xy_m, c.root_xy_m)


def test_given_goals_are_reached_and_stopped_at(floor: OccupancyGrid) -> None:
    params = WalkerParams(pause_prob=1.0, uturn_prob=0.0)
    walk = simulate_walk(floor, 120.0, np.random.default_rng(4), params=params, goals_xy_m=GOALS_XY_M)
    gap = np.linalg.norm(walk.root_xy_m[:, None, :] - GOALS_XY_M[None], axis=-1)  # (N, G)
    assert (gap.min(axis=0) < 0.08).all(), f"closest approach to each goal {gap.min(axis=0).round(3)}"
    # Every long stop is at a goal (snapped to the 0.1 m planning lattice).
    for run in _runs(stationary(walk)):
        if run[0].stop - run[0].start > RATE_HZ:
            assert gap[run[0]].min() < 0.08


def test_smooth_noise_has_unit_variance_and_is_smooth() -> None:
    x = smooth_noise(200_000, 1.0 / RATE_HZ, 1.5, np.random.default_rng(0))
    assert x.std() == pytest.approx(1.0, rel=0.05) and abs(x.mean()) < 0.05
    assert np.abs(np.diff(x)).max() < 0.1


def test_bad_requests_are_refused(floor: OccupancyGrid) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(SimError, match="must be positive and finite"):
        simulate_walk(floor, 0.0, rng)
    with pytest.raises(SimError, match="from any point with clearance"):
        simulate_walk(floor, 10.0, rng, goals_xy_m=np.array([[6.0, 9.0], [10.0, 3.0]]))
    with pytest.raises(SimError, match=r"\(G, 2\) array with G >= 2"):
        simulate_walk(floor, 10.0, rng, goals_xy_m=np.array([[6.0, 9.0]]))
    with pytest.raises(SimError, match=r"pause_prob = 1\.5: a probability"):
        WalkerParams(pause_prob=1.5)
    with pytest.raises(SimError, match="low <= high"):
        WalkerParams(speed_normal_mps=(1.5, 1.0))
