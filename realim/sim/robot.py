"""The follow-ahead robot of Sim-IM: a unicycle that drives ahead of the walker, and what its cameras see.

The robot tracks a reference point about `lead_m` ahead of the person along the person's own future path (the
simulator knows it), so it stays in the corridor and turns with them. When the person is about to turn back,
the reference veers aside, folds back past them and ends up ahead on their way back: the robot turns
around and passes the person before they reach the turning point (docs/sim/walkers-and-robot.md).

The cameras are a rig profile's (`realim.raw.rig`, default `SIM_IM_RIG`, the jiang2024 profile), so the truth
sequences, the raw recordings and the converter all read one definition of them.
"""

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from scipy import ndimage

from realim.errors import SimError
from realim.format.maps import OCCUPIED_THRESH, OccupancyGrid
from realim.format.sequence import PoseSource, RobotTrack
from realim.geometry import invert, planar_pose, transform_points, wrap_angle
from realim.raw.rig import DEFAULT_RIG, CameraSpec, load_rig
from realim.sim.params import check_finite_nonnegative, check_positive
from realim.sim.planner import PlanningGraph, build_planning_graph, node_path
from realim.sim.walker import STEP_M, Walk, smooth_noise
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat

__all__ = [
    "SIM_IM_RIG",
    "RobotParams",
    "fraction_in_view",
    "lead_reference",
    "person_in_view",
    "person_points_map",
    "person_reversals",
    "points_in_view",
    "simulate_robot",
]

_REVERSAL_TURN_RAD: Final = 2.5  # the person's direction turns more than this within the window: a U-turn
_FACE_BLEND_MPS: Final = 0.3  # below this commanded speed the robot turns its camera toward the person
_REFERENCE_SMOOTH_S: Final = 0.15  # time smoothing of the reference point
_END_EXTENSION_M: Final = 4.0  # the person's path is extended straight past its end by this much
# Passing the person before their U-turn: the reference veers aside over _PASS_RAMP_M before the tip, stays
# aside until _PASS_HOLD_M past the person, and is back in line _PASS_RAMP_M later.
_PASS_HOLD_M: Final = 0.5
_PASS_RAMP_M: Final = 1.0
# Steps toward a wall stop at this much beyond the footprint radius (bilinear clearance between cell centres
# differs from the distance to the nearest blocked cell by up to half a cell diagonal).
_SAFETY_MARGIN_M: Final = 0.04
# A robot more than _CHASE_FROM_M from its reference whose straight way there is blocked aims instead at the
# latest reference sample in sight (one in _CHASE_STEP_SAMPLES of the last _CHASE_BACK_SAMPLES), each way
# checked at _CHASE_LINE_SAMPLES points.
_CHASE_FROM_M: Final = 0.75
_CHASE_BACK_SAMPLES: Final = 120
_CHASE_STEP_SAMPLES: Final = 6
_CHASE_LINE_SAMPLES: Final = 24
_REPLAN_S: Final = 1.0  # a robot with no reference sample in sight replans its detour this often
_HOLD_SPEED_MPS: Final = 0.1  # a reference slower than this, and nearer than _HOLD_RADIUS_M, is held at
_HOLD_RADIUS_M: Final = 0.3
_SLIDE_BAND_M: Final = 0.1  # within this of its radius from a wall, the robot stops pushing into it
_SLIDE_LEAN: Final = 0.3  # and leans away from it by this fraction of its speed
_AVOID_BAND_M: Final = 0.8  # within this of the keep-out radius, the robot steers around the person
_KEEP_OUT_GAIN_PER_S: Final = 2.0

# Sim-IM's robot carries the cameras of the default rig profile (realim/raw/rigs/jiang2024.yaml): its one definition.
SIM_IM_RIG: Final = load_rig(DEFAULT_RIG)


@dataclass(frozen=True)
class RobotParams:
    """How the follow-ahead robot drives.

    Attributes:
        lead_m: how far ahead of the person, along their future path, the robot aims to be.
        lead_jitter_m: standard deviation of slow variations of the lead (an operator is not a metronome).
        lead_jitter_time_s: correlation time of those variations.
        v_max_mps: forward speed limit.
        w_max_rad_s: turn-rate limit.
        accel_max_mps2: linear acceleration limit.
        ang_accel_max_rad_s2: angular acceleration limit.
        response_time_s: time constant of the first-order response of speed and turn rate to commands.
        position_gain_per_s: feedback gain on the position error to the reference.
        yaw_gain_per_s: feedback gain on the heading error.
        radius_m: footprint radius; the footprint always stays on free cells.
        clearance_margin_m: the reference is pushed this far beyond the footprint from walls.
        keep_out_m: inside this distance from the person's root the robot is pushed away from them.
        pass_offset_m: sideways offset of the reference while it passes the person before their U-turn.
        uturn_window_m: half the path length over which a U-turn of the person is detected.
    """

    lead_m: float = 2.0
    lead_jitter_m: float = 0.15
    lead_jitter_time_s: float = 4.0
    v_max_mps: float = 2.0
    w_max_rad_s: float = 1.5
    accel_max_mps2: float = 1.5
    ang_accel_max_rad_s2: float = 4.0
    response_time_s: float = 0.2
    position_gain_per_s: float = 1.5
    yaw_gain_per_s: float = 3.0
    radius_m: float = 0.3
    clearance_margin_m: float = 0.1
    keep_out_m: float = 0.5
    pass_offset_m: float = 0.8
    uturn_window_m: float = 0.75

    def __post_init__(self) -> None:
        check_finite_nonnegative(self)
        check_positive(
            self,
            (
                "lead_m",
                "v_max_mps",
                "w_max_rad_s",
                "accel_max_mps2",
                "ang_accel_max_rad_s2",
                "response_time_s",
                "radius_m",
                "lead_jitter_time_s",
                "uturn_window_m",
            ),
        )


def simulate_robot(
    walk: Walk,
    grid: OccupancyGrid,
    rng: np.random.Generator,
    *,
    params: RobotParams = RobotParams(),
) -> RobotTrack:
    """Drive the follow-ahead robot in front of a walker.

    Args:
        walk: the person's walk (the robot knows its whole future).
        grid: truth occupancy grid the walk was made on.
        rng: random generator (lead variations); the same state gives identical arrays.
        params: how the robot drives.

    Returns:
        The robot track at the walk's times (`t` = `walk.t_s`, seconds from the walk's start: the caller adds
        the epoch), `T_map_base` on the floor plane, every pose `PoseSource.TRUTH`.

    Raises:
        SimError: the walk is shorter than two frames, or the robot's start has no room for its footprint.
    """
    if walk.t_s.size < 2:
        msg = f"walk has {walk.t_s.size} frame(s); the robot needs at least 2"
        raise SimError(msg)
    ref_xy = lead_reference(walk, grid, rng, params=params)
    dt = 1.0 / walk.rate_hz
    ref_vel = np.gradient(ref_xy, dt, axis=0)
    # The reference may move faster than the robot can (a wall push, a U-turn); never ask for more.
    ref_vel *= np.minimum(1.0, params.v_max_mps / np.maximum(np.linalg.norm(ref_vel, axis=1), 1e-9))[:, None]
    if grid.clearance_at(ref_xy[0]) < params.radius_m:
        msg = (f"robot start ({ref_xy[0, 0]:.2f}, {ref_xy[0, 1]:.2f}) m has clearance below its radius "
               f"{params.radius_m} m; start the walk somewhere roomier")  # fmt: skip
        raise SimError(msg)
    pose = _drive(ref_xy, ref_vel, walk.root_xy_m, dt, grid, params)
    return RobotTrack(t=walk.t_s.astype(np.float64, copy=True), T_map_base=planar_pose(*pose.T),
                      source=np.full(walk.t_s.size, PoseSource.TRUTH, dtype=np.uint8))  # fmt: skip


def _person_path(walk: Walk) -> tuple[NDArrayF64, NDArrayF64, NDArrayF64]:
    """The person's arc length per frame (N,), and their path (P,) arc -> (P, 2) xy, extended past its end."""
    step = np.linalg.norm(np.diff(walk.root_xy_m, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    moved = np.concatenate([[True], step > 1e-9])
    path_s, path_xy = s[moved], walk.root_xy_m[moved]
    back = np.interp(max(path_s[-1] - 0.5, 0.0), path_s, np.arange(path_s.size))
    tail = path_xy[-1] - path_xy[int(back)]
    heading = tail / max(float(np.linalg.norm(tail)), 1e-9)
    path_s = np.append(path_s, path_s[-1] + _END_EXTENSION_M)
    path_xy = np.vstack([path_xy, path_xy[-1] + _END_EXTENSION_M * heading])
    return s, path_s, path_xy


def _at(path_s: NDArrayF64, path_xy: NDArrayF64, s_m: NDArrayFloat | float) -> NDArrayF64:
    """Points (..., 2) of a path at arc lengths (...,)."""
    return np.stack([np.interp(s_m, path_s, path_xy[:, 0]), np.interp(s_m, path_s, path_xy[:, 1])], axis=-1)


def person_reversals(walk: Walk, *, window_m: float = 0.75) -> NDArrayF64:
    """Arc lengths along the person's path where they turn back (U-turns, on the spot or on a tight arc).

    A U-turn is where the direction of the path `window_m` ahead differs from that `window_m` behind by more
    than about 143 deg; each stretch of such points counts once, at its middle.

    Args:
        walk: the walk.
        window_m: half window, metres.

    Returns:
        (E,) arc lengths from the walk's start, metres, increasing.
    """
    _, path_s, path_xy = _person_path(walk)
    s = np.arange(0.0, path_s[-2], STEP_M)
    if s.size < 3:
        return np.zeros(0)
    xy = _at(path_s, path_xy, s)
    d = np.diff(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    k = max(1, round(window_m / STEP_M))
    if yaw.size <= 2 * k:
        return np.zeros(0)
    turned = np.abs(wrap_angle(yaw[2 * k :] - yaw[: -2 * k])) > _REVERSAL_TURN_RAD
    labels, n = ndimage.label(turned)
    centres = ndimage.mean(np.arange(turned.size), labels, np.arange(1, n + 1))
    return s[np.round(np.asarray(centres)).astype(np.int64) + k] if n else np.zeros(0)


def lead_reference(
    walk: Walk,
    grid: OccupancyGrid,
    rng: np.random.Generator,
    *,
    params: RobotParams = RobotParams(),
) -> NDArrayF64:
    """Where the robot aims to be at each frame: ahead of the person along their future path.

    The point `lead_m` (plus slow jitter) ahead along the person's path. Before a U-turn that point runs
    through the turn and back toward the person; there it is offset sideways by `pass_offset_m` (see
    `_passing_offset`) from one metre before the turning point until it is past the person, so the robot
    passes them and is ahead when they walk back. The result is smoothed in time and pushed away from walls
    to `radius_m + clearance_margin_m` where the passage allows.

    Args:
        walk: the person's walk.
        grid: truth grid.
        rng: random generator (lead jitter).
        params: robot parameters.

    Returns:
        (N, 2) reference points in `map`, metres.
    """
    s, path_s, path_xy = _person_path(walk)
    lead = params.lead_m + params.lead_jitter_m * smooth_noise(s.size, 1.0 / walk.rate_hz,
                                                               params.lead_jitter_time_s, rng)  # fmt: skip
    q = s + lead  # arc length of the reference along the person's path
    aside = np.zeros((s.size, 2))
    for s_e in person_reversals(walk, window_m=params.uturn_window_m):  # a handful per walk
        s_tip, offset = _passing_offset(path_s, path_xy, s_e, grid, params)
        # The reference veers aside as it nears the tip, folds back along the way the person will return,
        # meets them where their separation along the corridor, 2 (s_tip - s) - lead, crosses zero (passing
        # aside), and merges back once past them.
        separation = 2.0 * (s_tip - s) - lead
        veer = _smoothstep((s + lead - s_tip + _PASS_RAMP_M) / _PASS_RAMP_M)
        merge = 1.0 - _smoothstep((-separation - _PASS_HOLD_M) / _PASS_RAMP_M)
        weight = np.where(s < s_tip, np.where(separation > 0, veer, merge), 0.0)
        aside += weight[:, None] * offset
    ref = _at(path_s, path_xy, q) + aside
    clear_m = params.radius_m + params.clearance_margin_m
    ref = _push_from_walls(ref, grid, clear_m)
    ref = ndimage.gaussian_filter1d(ref, _REFERENCE_SMOOTH_S * walk.rate_hz, axis=0, mode="nearest")
    return _push_from_walls(ref, grid, clear_m)


def _passing_offset(path_s: NDArrayF64, path_xy: NDArrayF64, s_e: float, grid: OccupancyGrid,
                    p: RobotParams) -> tuple[float, NDArrayF64]:  # fmt: skip
    """How the robot passes the person before a U-turn at arc `s_e`: the tip's arc length, (2,) side offset.

    The tip is the point of the turn farthest along the approach direction. The robot passes `pass_offset_m`
    to the side of the approach line: on the side of the way back for a tight arc (it is already offset
    there), else on the roomier side.
    """
    d_in = _at(path_s, path_xy, s_e - 1.0) - _at(path_s, path_xy, s_e - 2.0)
    d_in /= max(float(np.linalg.norm(d_in)), 1e-9)
    left = np.array([-d_in[1], d_in[0]])
    around = np.linspace(s_e - 1.0, s_e + 1.0, 41)
    s_tip = float(around[np.argmax(_at(path_s, path_xy, around) @ d_in)])
    tip = _at(path_s, path_xy, s_tip)
    back_side = float(left @ (_at(path_s, path_xy, s_tip + 1.5) - tip))
    if abs(back_side) > 0.15:
        side = math.copysign(1.0, back_side)
    else:
        room = grid.clearance_at(tip + np.outer([1.0, -1.0], left) * p.pass_offset_m)
        side = 1.0 if room[0] >= room[1] else -1.0
    return s_tip, side * p.pass_offset_m * left


def _smoothstep(x: NDArrayFloat) -> NDArrayF64:
    x = np.clip(x, 0.0, 1.0)
    return np.asarray(x * x * (3.0 - 2.0 * x))


def _push_from_walls(xy_m: NDArrayF64, grid: OccupancyGrid, clearance_m: float, iterations: int = 4) -> NDArrayF64:
    """Move points up the clearance gradient until they have `clearance_m` (or the passage is too narrow)."""
    field_m = grid.clearance_field()
    grad_y, grad_x = np.gradient(field_m, grid.resolution_m)
    out = xy_m.copy()
    for _ in range(iterations):
        short = np.maximum(clearance_m - grid.clearance_at(out), 0.0)
        if not short.any():
            break
        rc = np.clip(grid.cell_of(out), 0, np.array(grid.shape) - 1)
        g = np.stack([np.asarray(grad_x)[rc[:, 0], rc[:, 1]], np.asarray(grad_y)[rc[:, 0], rc[:, 1]]], axis=-1)
        out += short[:, None] * g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
    return out


class _ScalarField:
    """Clearance and its gradient at single points, bilinear between cell centres, for the per-step loop."""

    def __init__(self, grid: OccupancyGrid) -> None:
        field_m = grid.clearance_field()
        grad_y, grad_x = np.gradient(field_m, grid.resolution_m)
        self.layers = np.stack([field_m, grad_x, grad_y], axis=-1)
        self.res, (self.x0, self.y0) = grid.resolution_m, grid.origin_xy_m
        self.h, self.w = field_m.shape

    def at(self, x: float, y: float) -> tuple[float, float, float]:
        """Clearance (metres, 0 off the grid) and its gradient (x, y) at a point."""
        fx, fy = (x - self.x0) / self.res - 0.5, (y - self.y0) / self.res - 0.5
        c, r = math.floor(fx), math.floor(fy)
        if not (0 <= r < self.h - 1 and 0 <= c < self.w - 1):
            return 0.0, 0.0, 0.0
        ax, ay = fx - c, fy - r
        cell = self.layers[r : r + 2, c : c + 2]
        mixed = (1 - ay) * ((1 - ax) * cell[0, 0] + ax * cell[0, 1]) + ay * ((1 - ax) * cell[1, 0] + ax * cell[1, 1])
        return float(mixed[0]), float(mixed[1]), float(mixed[2])


def _drive(ref_xy: NDArrayF64, ref_vel: NDArrayF64, person_xy: NDArrayF64, dt: float, grid: OccupancyGrid,
           p: RobotParams) -> NDArrayF64:  # fmt: skip
    """Closed-loop unicycle tracking of the reference; returns (N, 3) x, y, yaw per frame.

    Each step depends on the last (feedback, lag, limits), so this is a plain loop over frames on Python
    floats. The desired velocity u is the reference velocity plus a gain times the position error. A robot
    left more than `_CHASE_FROM_M` behind aims at the latest point of the reference's trail it can reach in a
    straight line, and if there is none, along a detour planned on the lattice (`_Detour`). Near the person,
    the part of u heading into them turns around them (`_around_person`); near a wall, the part heading into
    it is dropped and u leans away (the robot slides along). The robot steers along u and drives forward at
    u's component along its heading; when u is small it turns its rear camera to the person. Speed and turn
    rate follow their commands through a first-order lag, within the limits. A step that would take the
    footprint closer to a wall than radius + `_SAFETY_MARGIN_M` is not taken.
    """
    field = _ScalarField(grid)
    n = ref_xy.shape[0]
    out = np.empty((n, 3))
    x, y = float(ref_xy[0, 0]), float(ref_xy[0, 1])
    yaw = math.atan2(y - person_xy[0, 1], x - person_xy[0, 0])
    v = omega = 0.0
    ref, ref_v, person = ref_xy.tolist(), ref_vel.tolist(), person_xy.tolist()
    lag = min(1.0, dt / p.response_time_s)
    floor_m = p.radius_m + _SAFETY_MARGIN_M
    detour = _Detour(grid, p.radius_m + p.clearance_margin_m, round(_REPLAN_S / dt))
    for i in range(n):
        out[i] = (x, y, yaw)
        (rx, ry), (rvx, rvy), (px, py) = ref[i], ref_v[i], person[min(i + 1, n - 1)]
        behind_m = math.hypot(rx - x, ry - y)
        j = _in_sight(ref_xy, i, x, y, grid, p.radius_m) if behind_m > _CHASE_FROM_M else i
        if j >= 0:  # the reference, or the latest point of its trail in sight (cutting no corner)
            (rx, ry), (rvx, rvy) = ref[j], ref_v[j]
            ex, ey = rx - x, ry - y
            if math.hypot(rvx, rvy) < _HOLD_SPEED_MPS and math.hypot(ex, ey) < _HOLD_RADIUS_M:
                ex = ey = 0.0  # parked near a still reference: hold, facing the person, rather than hunt for it
            ux, uy = rvx + p.position_gain_per_s * ex, rvy + p.position_gain_per_s * ey
        else:  # lost behind walls: head for the next waypoint of a detour, as fast as the lag asks
            wx, wy = detour.waypoint(i, x, y, ref_xy[i])
            scale = min(p.v_max_mps, p.position_gain_per_s * behind_m) / max(math.hypot(wx - x, wy - y), 1e-6)
            ux, uy = scale * (wx - x), scale * (wy - y)
        if math.hypot(px - x, py - y) < p.keep_out_m + _AVOID_BAND_M:
            ux, uy = _around_person(ux, uy, x, y, px, py, field, p)
        c_old, gx, gy = field.at(x, y)
        into = ux * gx + uy * gy
        if c_old < p.radius_m + _SLIDE_BAND_M and into < 0:  # slide along the wall, leaning away from it
            lean = _SLIDE_LEAN * math.hypot(ux, uy)
            ux, uy = ux - into * gx + lean * gx, uy - into * gy + lean * gy
        speed = math.hypot(ux, uy)
        face = math.atan2(y - py, x - px)
        target = face + min(1.0, speed / _FACE_BLEND_MPS) * _wrap(math.atan2(uy, ux) - face)
        omega_cmd = max(-p.w_max_rad_s, min(p.w_max_rad_s, p.yaw_gain_per_s * _wrap(target - yaw)))
        v_cmd = max(0.0, min(p.v_max_mps, ux * math.cos(yaw) + uy * math.sin(yaw)))
        v += max(-p.accel_max_mps2 * dt, min(p.accel_max_mps2 * dt, (v_cmd - v) * lag))
        omega += max(-p.ang_accel_max_rad_s2 * dt, min(p.ang_accel_max_rad_s2 * dt, (omega_cmd - omega) * lag))
        heading = yaw + 0.5 * omega * dt
        nx, ny = x + v * dt * math.cos(heading), y + v * dt * math.sin(heading)
        c_new = field.at(nx, ny)[0]
        if c_new < c_old and c_new < floor_m:  # never closer to a wall than the floor
            v, nx, ny = 0.0, x, y
        x, y, yaw = nx, ny, _wrap(yaw + omega * dt)
    return out


def _in_sight(ref_xy: NDArrayF64, i: int, x: float, y: float, grid: OccupancyGrid, clearance_m: float) -> int:
    """The latest of the last `_CHASE_BACK_SAMPLES` reference samples that the robot can drive to in a straight
    line with `clearance_m` all along (the reference's trail is clear of walls); -1 if none is."""
    back = np.arange(i, max(-1, i - _CHASE_BACK_SAMPLES), -_CHASE_STEP_SAMPLES)
    clear = _clear_lines(grid, np.array([x, y]), ref_xy[back], clearance_m)
    return int(back[np.argmax(clear)]) if clear.any() else -1


def _clear_lines(grid: OccupancyGrid, from_xy: NDArrayF64, to_xy: NDArrayF64, clearance_m: float) -> NDArrayBool:
    """(K,) whether straight lines from a point to (K, 2) points keep `clearance_m` at `_CHASE_LINE_SAMPLES`
    points each (the start excluded: the robot may be just inside the margin there)."""
    u = np.linspace(0.0, 1.0, _CHASE_LINE_SAMPLES + 1)[None, 1:, None]
    return np.asarray((grid.clearance_at(from_xy + u * (to_xy - from_xy)[:, None, :]) >= clearance_m).all(axis=1))


class _Detour:
    """A way around walls for a robot that has lost sight of its reference: a shortest path on the planning
    lattice (built on first need), replanned every `replan_steps` steps while needed."""

    def __init__(self, grid: OccupancyGrid, clearance_m: float, replan_steps: int) -> None:
        self.grid, self.clearance_m, self.replan_steps = grid, clearance_m, replan_steps
        self.graph: PlanningGraph | None = None
        self.path_xy = np.zeros((0, 2))
        self.planned_at = -replan_steps

    def waypoint(self, i: int, x: float, y: float, goal_xy: NDArrayF64) -> tuple[float, float]:
        """The farthest point of the path to `goal_xy` in sight from (x, y) (its first point if none is)."""
        here = np.array([x, y])
        if i - self.planned_at >= self.replan_steps:
            self.planned_at = i
            if self.graph is None:
                self.graph = build_planning_graph(self.grid, min_clearance_m=self.clearance_m)
            (start, goal), _ = self.graph.nearest_node(np.stack([here, goal_xy]))
            cost, pred = self.graph.shortest_paths(int(start))
            nodes = node_path(pred, int(goal)) if np.isfinite(cost[goal]) else np.array([int(start)])
            self.path_xy = self.graph.xy_m[nodes]
        clear = _clear_lines(self.grid, here, self.path_xy, self.clearance_m)
        k = int(np.flatnonzero(clear)[-1]) if clear.any() else 0
        return float(self.path_xy[k, 0]), float(self.path_xy[k, 1])


def _around_person(ux: float, uy: float, x: float, y: float, px: float, py: float, field: _ScalarField,
                   p: RobotParams) -> tuple[float, float]:  # fmt: skip
    """Desired velocity near the person: what heads into them turns around them; inside `keep_out_m`, a push.

    The part of u toward the person becomes a sideways part of the same size, on the side u already leans to
    (or the roomier side when it heads straight at them), so a robot that must get past the person (at a
    U-turn, or left behind) goes around them.
    """
    d = max(math.hypot(px - x, py - y), 1e-6)
    ex, ey = (px - x) / d, (py - y) / d
    toward = ux * ex + uy * ey
    if toward > 0:
        tx, ty = ux - toward * ex, uy - toward * ey
        side = -tx * ey + ty * ex  # > 0: u leans to the left of the line to the person
        if abs(side) < 1e-3:
            side = field.at(x - 0.5 * ey, y + 0.5 * ex)[0] - field.at(x + 0.5 * ey, y - 0.5 * ex)[0]
        sign = 1.0 if side >= 0 else -1.0
        ux, uy = tx - sign * toward * ey, ty + sign * toward * ex
    if d < p.keep_out_m:
        push = _KEEP_OUT_GAIN_PER_S * (p.keep_out_m - d)
        ux, uy = ux - push * ex, uy - push * ey
    return ux, uy


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def person_points_map(
    walk: Walk, *, hip_height_m: float = 0.95, shoulder_height_m: float = 1.45, shoulder_half_width_m: float = 0.2
) -> NDArrayF64:
    """Stand-in body points of the walker: root and both shoulders, from the root track and torso yaw.

    Args:
        walk: the walk.
        hip_height_m: root height above the floor, metres.
        shoulder_height_m: shoulder height, metres.
        shoulder_half_width_m: half the shoulder breadth, metres.

    Returns:
        (N, 3, 3) points in `map`, metres: root, left shoulder, right shoulder.
    """
    n = walk.t_s.size
    root = np.column_stack([walk.root_xy_m, np.full(n, hip_height_m)])
    left = np.column_stack([-np.sin(walk.torso_yaw_rad), np.cos(walk.torso_yaw_rad), np.zeros(n)])
    mid = root + np.array([0.0, 0.0, shoulder_height_m - hip_height_m])
    return np.stack([root, mid + shoulder_half_width_m * left, mid - shoulder_half_width_m * left], axis=1)


def points_in_view(robot: RobotTrack, points_map: NDArrayFloat, *, camera: CameraSpec = SIM_IM_RIG.rear) -> NDArrayBool:
    """Which points a robot camera sees: in front, inside the image, within depth range (no occlusion test).

    Args:
        robot: the robot track.
        points_map: (M, K, 3) points in `map` per robot frame, metres; NaN points are never seen.
        camera: the rig camera (its model with distortion, mount and depth range).

    Returns:
        (M, K) True where seen.

    Raises:
        SimError: `points_map` does not have one row of points per robot pose.
    """
    pts = np.asarray(points_map, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[0] != robot.t.size or pts.shape[2] != 3:
        msg = f"points_map has shape {pts.shape}; expected ({robot.t.size}, K, 3), one row per robot pose"
        raise SimError(msg)
    T_optical_map = invert(robot.T_map_base @ camera.mount.T_base_optical)
    cam = transform_points(T_optical_map, pts)
    _, seen = camera.camera.project(cam)
    return np.asarray(seen & (cam[..., 2] <= camera.depth_max_m))


def fraction_in_view(
    robot: RobotTrack, points_map: NDArrayFloat, *, camera: CameraSpec = SIM_IM_RIG.rear
) -> NDArrayF64:
    """Per-frame fraction of points a robot camera sees (see `points_in_view`).

    Args:
        robot: the robot track.
        points_map: (M, K, 3) points in `map` per robot frame, metres.
        camera: the rig camera (default Sim-IM's rear D435).

    Returns:
        (M,) fraction in [0, 1].
    """
    return np.asarray(points_in_view(robot, points_map, camera=camera).mean(axis=1))


def person_in_view(
    robot: RobotTrack, walk: Walk, *, camera: CameraSpec = SIM_IM_RIG.rear, grid: OccupancyGrid | None = None
) -> NDArrayBool:
    """Per frame, whether the camera sees the person: root and both shoulders in view and in depth range.

    Args:
        robot: the robot track, at the walk's times.
        walk: the walk.
        camera: the rig camera (default Sim-IM's rear D435).
        grid: if given, the line of sight from the camera to the root must also cross no occupied cell.

    Returns:
        (N,) True where the person is seen.
    """
    seen = points_in_view(robot, person_points_map(walk), camera=camera).all(axis=1)
    if grid is None:
        return np.asarray(seen)
    cam_xy = (robot.T_map_base @ camera.mount.T_base_optical)[:, :2, 3]
    u = np.linspace(0.0, 1.0, 32)
    ray = cam_xy[:, None, :] + u[None, :, None] * (walk.root_xy_m - cam_xy)[:, None, :]
    blocked = (grid.value_at(ray) >= OCCUPIED_THRESH * 100).any(axis=1)
    return np.asarray(seen & ~blocked)
