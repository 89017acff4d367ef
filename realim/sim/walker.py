"""Goal-directed walkers through a building: the root's motion, torso and head heading over time.

A walk is made in four steps (docs/sim/walkers-and-robot.md):
1. legs: successive goals, each reached by a clearance-weighted shortest path on the planning lattice, shortcut
   by line of sight; some legs are cut short where there is room and the next goal lies behind (U-turns);
2. runs: legs joined between stops (pauses, U-turns on the spot), with tight arcs for the other U-turns, and
   smoothed within the clearance the walker keeps;
3. timing: a speed profile along each run (style target speed, curvature and acceleration limits) gives
   the arc length travelled at every frame, with stops in between;
4. headings: the torso follows the direction of motion (plus the crab offset), turns on the spot during stops
   at a limited rate, and the head looks into turns, sways and glances.
"""

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, fields
from enum import IntEnum, unique
from typing import Final

import numpy as np
from scipy import signal

from realim.errors import SimError
from realim.format.maps import OccupancyGrid
from realim.geometry import wrap_angle
from realim.sim.params import check_finite_nonnegative, check_positive
from realim.sim.planner import (
    PlanningGraph,
    build_planning_graph,
    heading_and_curvature,
    node_path,
    resample_polyline,
    segment_min_clearance,
    shortcut_path,
    smooth_within_clearance,
)
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat, NDArrayInt, NDArrayU8

__all__ = [
    "REVERSAL_RAD",
    "STEP_M",
    "StyleCode",
    "Walk",
    "WalkerParams",
    "simulate_walk",
    "smooth_noise",
    "speed_profile",
    "stationary",
]

STEP_M: Final = 0.05  # arc-length spacing of the smoothed path samples
REVERSAL_RAD: Final = 2.0  # a change of direction above this (about 115 deg) is a U-turn, not a corner
_DIRECTION_PROBE_M: Final = 0.5  # arc length over which a leg's start and end directions are measured
_TURN_MARGIN_S: Final = 0.4  # standing time added to an on-the-spot turn
_GOAL_TRIES: Final = 12  # goal draws before accepting one that (does not) turn back
_GOAL_SNAP_M: Final = 1.0  # how far a given goal may lie from the walkable lattice
# Share of the torso's yaw-rate limit left to crab offsets ramping in and out; turns along the path and on the
# spot use the rest, so that the sum never exceeds the limit.
_CRAB_RAMP_SHARE: Final = 1.0 / 3.0


@unique
class StyleCode(IntEnum):
    """Per-frame walking style (matches `realim.format.sequence.Style` by name)."""

    NORMAL = 0
    CRAB = 1
    VARYING_SPEED = 2


@dataclass(frozen=True)
class Walk:
    """Root motion of a simulated walker, sampled uniformly in time.

    Attributes:
        t_s: (N,) seconds from the start of the walk, uniform at `rate_hz`.
        root_xy_m: (N, 2) planned pelvis (hip-centre) position on the floor, `map`, metres.
        torso_yaw_rad: (N,) facing of the pelvis/torso in `map` (yaw about +z). Equals the direction of motion
            for normal walking; differs from it when crab-walking (side-stepping).
        head_yaw_rad: (N,) head yaw relative to the torso, radians (looking around).
        style: (N,) uint8 `StyleCode`.
        rate_hz: sampling rate.
    """

    t_s: NDArrayF64
    root_xy_m: NDArrayF64
    torso_yaw_rad: NDArrayF64
    head_yaw_rad: NDArrayF64
    style: NDArrayU8
    rate_hz: float


@dataclass(frozen=True)
class WalkerParams:
    """How one actor walks. Ranges are (low, high) and drawn uniformly.

    Attributes:
        speed_normal_mps: cruising speed of a normal-walking segment.
        speed_varying_mps: range the varying-speed style redraws its target speed from.
        speed_crab_mps: cruising speed while side-stepping.
        accel_mps2: limit on speeding up and slowing down along the path.
        lateral_accel_mps2: limit on v^2 * curvature: the walker slows into sharp turns.
        yaw_rate_rad_s: limit on how fast the torso turns (also caps speed * curvature).
        pause_prob: chance of standing still on reaching a goal.
        pause_s: how long a pause lasts.
        uturn_prob: chance per leg of cutting it short and turning back to a goal behind.
        uturn_arc_prob: chance a U-turn is a tight arc rather than a turn on the spot.
        uturn_radius_m: radius of a tight-arc U-turn.
        uturn_clearance_m: clearance needed where a leg is cut short for a U-turn (room for the robot to pass).
        crab_prob: chance a style segment is crab walking.
        crab_offset_rad: torso heading off the direction of motion while crab walking (sign drawn too).
        varying_prob: chance a style segment is varying speed.
        style_segment_s: nominal duration of a style segment.
        speed_redraw_s: how often the varying-speed style redraws its target speed.
        head_yaw_max_rad: head yaw limit relative to the torso.
        head_sway_rad: standard deviation of the head's smooth random sway.
        head_sway_time_s: correlation time of the sway.
        head_lead_s: the head looks where the walk heads this far ahead in time.
        glance_rate_hz: mean rate of glances (quick looks aside and back).
        glance_rad: glance amplitude.
        glance_s: glance duration.
        plan_cell_m: planning lattice spacing.
        clearance_min_m: lattice points closer than this to a non-free cell are forbidden.
        clearance_weight: how strongly path costs push away from walls (see `build_planning_graph`).
        shortcut_clearance_m: clearance a line-of-sight shortcut or a U-turn arc must keep.
        root_clearance_m: clearance the smoothed root path keeps (where the planned path has it).
        smooth_sigma_m: Gaussian smoothing length of the path.
        goal_clearance_m: clearance of randomly drawn goals (room for the robot to get around the walker when
            they turn back there).
        goal_far_power: random goals are drawn with probability proportional to path cost to this power.
        min_leg_m: goals closer than this (straight line) are not drawn while farther ones exist.
    """

    speed_normal_mps: tuple[float, float] = (1.0, 1.5)
    speed_varying_mps: tuple[float, float] = (0.6, 1.8)
    speed_crab_mps: tuple[float, float] = (0.6, 1.0)
    accel_mps2: float = 0.8
    lateral_accel_mps2: float = 1.0
    yaw_rate_rad_s: float = 3.0
    pause_prob: float = 0.3
    pause_s: tuple[float, float] = (1.0, 4.0)
    uturn_prob: float = 0.15
    uturn_arc_prob: float = 0.5
    uturn_radius_m: tuple[float, float] = (0.35, 0.55)
    uturn_clearance_m: float = 1.0
    crab_prob: float = 0.2
    crab_offset_rad: tuple[float, float] = (math.radians(45.0), math.radians(90.0))
    varying_prob: float = 0.25
    style_segment_s: tuple[float, float] = (4.0, 10.0)
    speed_redraw_s: tuple[float, float] = (2.0, 5.0)
    head_yaw_max_rad: float = math.radians(70.0)
    head_sway_rad: float = math.radians(12.0)
    head_sway_time_s: float = 1.5
    head_lead_s: float = 0.8
    glance_rate_hz: float = 0.1
    glance_rad: tuple[float, float] = (math.radians(35.0), math.radians(70.0))
    glance_s: tuple[float, float] = (0.6, 1.6)
    plan_cell_m: float = 0.1
    clearance_min_m: float = 0.35
    clearance_weight: float = 0.5
    shortcut_clearance_m: float = 0.45
    root_clearance_m: float = 0.3
    smooth_sigma_m: float = 0.6
    goal_clearance_m: float = 1.0
    goal_far_power: float = 2.0
    min_leg_m: float = 4.0

    def __post_init__(self) -> None:
        check_finite_nonnegative(self)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_prob") and value > 1:
                msg = f"WalkerParams.{f.name} = {value!r}: a probability must lie in [0, 1]"
                raise SimError(msg)
        if self.crab_prob + self.varying_prob > 1:
            msg = f"WalkerParams: crab_prob + varying_prob = {self.crab_prob + self.varying_prob} exceeds 1"
            raise SimError(msg)
        check_positive(
            self,
            (
                "accel_mps2",
                "lateral_accel_mps2",
                "yaw_rate_rad_s",
                "head_sway_time_s",
                "plan_cell_m",
                "clearance_min_m",
                "speed_normal_mps",
                "speed_varying_mps",
                "speed_crab_mps",
                "style_segment_s",
                "speed_redraw_s",
                "glance_s",
            ),
        )
        if self.root_clearance_m > self.clearance_min_m:
            msg = (f"WalkerParams.root_clearance_m = {self.root_clearance_m} exceeds clearance_min_m = "
                   f"{self.clearance_min_m}: the planner cannot guarantee it")  # fmt: skip
            raise SimError(msg)
        ramp_s = self.crab_offset_rad[1] / (_CRAB_RAMP_SHARE * self.yaw_rate_rad_s)
        if self.style_segment_s[0] < 2.0 * ramp_s:
            msg = (f"WalkerParams.style_segment_s starts at {self.style_segment_s[0]} s, shorter than two crab "
                   f"turns ({2.0 * ramp_s:.2f} s); lengthen it or raise yaw_rate_rad_s")  # fmt: skip
            raise SimError(msg)


@dataclass(frozen=True)
class _Leg:
    """One planned leg: a shortcut polyline, and what happens at its end."""

    xy_m: NDArrayF64  # (K, 2) vertices, metres
    pause_s: float  # standing time at the end (0: none)
    arc_radius_m: float  # radius if the turn at the end is a U-turn on an arc (0: on the spot)


@dataclass(frozen=True)
class _Run:
    """A smoothed stretch of path walked from standstill to standstill."""

    xy_m: NDArrayF64  # (P, 2) points every ~STEP_M, metres
    s_m: NDArrayF64  # (P,) arc length from the run's start, metres
    yaw_rad: NDArrayF64  # (P,) unwrapped tangent direction, radians
    curvature: NDArrayF64  # (P,) 1/m


@dataclass(frozen=True)
class _Styles:
    """Style segments along the route's arc length."""

    start_m: NDArrayF64  # (G,) arc length where each segment starts, increasing from 0
    speed_mps: NDArrayF64  # (G,) target speed
    code: NDArrayU8  # (G,) StyleCode
    offset_rad: NDArrayF64  # (G,) torso offset from the direction of motion (non-zero for crab)

    def index(self, s_m: NDArrayFloat) -> NDArrayInt:
        """Segment index at arc lengths (...,) metres."""
        return np.clip(np.searchsorted(self.start_m, s_m, side="right") - 1, 0, self.start_m.size - 1)


@dataclass(frozen=True)
class _Timeline:
    """Arc length over time as knots of constant acceleration, and the base (path) yaw over time."""

    t_s: NDArrayF64  # (Q,) knot times, non-decreasing
    s_m: NDArrayF64  # (Q,) route arc length at the knots
    v_mps: NDArrayF64  # (Q,) speed at the knots
    a_mps2: NDArrayF64  # (Q,) acceleration until the next knot
    yaw_t_s: NDArrayF64  # (Y,) strictly increasing times of the yaw knots
    yaw_rad: NDArrayF64  # (Y,) unwrapped direction of motion (turning on the spot during stops)
    path_s_m: NDArrayF64  # (P,) strictly increasing route arc length of the path samples
    path_xy_m: NDArrayF64  # (P, 2) path samples, metres

    @property
    def end_s(self) -> float:
        """Time the route ends, seconds."""
        return float(self.t_s[-1])

    def arc_at(self, t_s: NDArrayF64) -> tuple[NDArrayF64, NDArrayF64]:
        """Route arc length (metres) and speed (m/s) at times (N,) seconds."""
        k = np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, self.t_s.size - 1)
        tau = t_s - self.t_s[k]
        return self.s_m[k] + tau * (self.v_mps[k] + 0.5 * self.a_mps2[k] * tau), self.v_mps[k] + self.a_mps2[k] * tau

    def time_at(self, s_m: NDArrayFloat) -> NDArrayF64:
        """First time (seconds) the route reaches arc lengths (...,) metres."""
        first = np.concatenate([[True], np.diff(self.s_m) > 0])
        return np.asarray(np.interp(s_m, self.s_m[first], self.t_s[first]), dtype=np.float64)


def simulate_walk(
    grid: OccupancyGrid,
    duration_s: float,
    rng: np.random.Generator,
    *,
    params: WalkerParams = WalkerParams(),
    goals_xy_m: NDArrayFloat | None = None,
    rate_hz: float = 30.0,
) -> Walk:
    """Simulate one person walking from goal to goal through a building.

    Args:
        grid: truth occupancy grid of the floor.
        duration_s: length of the walk, seconds.
        rng: random generator; the same state gives identical arrays.
        params: how this actor walks.
        goals_xy_m: (G, 2) places to walk between in `map`, metres (G >= 2): junctions, halls, dead ends...
            Each is snapped to the walkable lattice. Default: random walkable points with
            `params.goal_clearance_m`, far ones preferred.
        rate_hz: sampling rate of the walk, Hz.

    Returns:
        The walk, N = round(duration_s * rate_hz) frames starting at t = 0.

    Raises:
        SimError: bad duration or rate, goals that are malformed or far from any walkable point, or a grid with
            nowhere to walk.
    """
    if not (math.isfinite(duration_s) and duration_s > 0 and math.isfinite(rate_hz) and rate_hz > 0):
        msg = f"walk duration {duration_s!r} s and rate {rate_hz!r} Hz must be positive and finite"
        raise SimError(msg)
    graph = build_planning_graph(grid, cell_m=params.plan_cell_m, min_clearance_m=params.clearance_min_m,
                                 clearance_weight=params.clearance_weight)  # fmt: skip
    goal_nodes = _goal_nodes(graph, goals_xy_m, params)
    leg_seed, style_seed, head_seed = rng.integers(2**63, size=3)
    start = int(goal_nodes[rng.integers(goal_nodes.size)])
    legs_iter = _legs(graph, grid, goal_nodes, start, np.random.default_rng(leg_seed), params)
    legs: list[_Leg] = []
    length_goal_m = duration_s * params.speed_normal_mps[1]
    while True:  # plan until the route lasts long enough; rarely more than one pass
        while sum(_polyline_length(leg.xy_m) for leg in legs) < length_goal_m:
            legs.append(next(legs_iter))
        runs, pauses = _runs(legs, grid, params)
        total_m = sum(float(run.s_m[-1]) for run in runs)
        styles = _style_segments(total_m, np.random.default_rng(style_seed), params)
        timeline = _timeline(runs, pauses, styles, params)
        if timeline.end_s >= duration_s:
            break
        length_goal_m *= 1.5
    t_s = np.arange(round(duration_s * rate_hz)) / rate_hz
    s_m, speed_mps = timeline.arc_at(t_s)
    root_xy = np.stack([np.interp(s_m, timeline.path_s_m, timeline.path_xy_m[:, i]) for i in (0, 1)], axis=-1)
    base_yaw = np.interp(t_s, timeline.yaw_t_s, timeline.yaw_rad)
    offset = _crab_offset(t_s, styles, timeline, params)
    ahead_yaw = np.interp(t_s + params.head_lead_s, timeline.yaw_t_s, timeline.yaw_rad)
    head = _head_yaw(t_s, ahead_yaw - base_yaw - offset, speed_mps, np.random.default_rng(head_seed), params)
    return Walk(t_s=t_s, root_xy_m=root_xy, torso_yaw_rad=wrap_angle(base_yaw + offset), head_yaw_rad=head,
                style=styles.code[styles.index(s_m)].astype(np.uint8), rate_hz=float(rate_hz))  # fmt: skip


def _goal_nodes(graph: PlanningGraph, goals_xy_m: NDArrayFloat | None, p: WalkerParams) -> NDArrayInt:
    """Lattice nodes the walker may head for: the given goals snapped, or every roomy node."""
    if goals_xy_m is None:
        nodes = np.flatnonzero(graph.clearance_m >= p.goal_clearance_m)
        if nodes.size < 2:
            msg = (f"no place with clearance >= {p.goal_clearance_m} m to walk to; pass goals_xy_m or lower "
                   "WalkerParams.goal_clearance_m")  # fmt: skip
            raise SimError(msg)
        return nodes
    goals = np.asarray(goals_xy_m, dtype=np.float64)
    if goals.ndim != 2 or goals.shape[0] < 2 or goals.shape[1] != 2 or not np.isfinite(goals).all():
        msg = f"goals_xy_m must be a finite (G, 2) array with G >= 2, got shape {goals.shape}"
        raise SimError(msg)
    snapped, dist = graph.nearest_node(goals)
    if (dist > _GOAL_SNAP_M).any():
        i = int(np.argmax(dist))
        msg = (f"goal {i} at ({goals[i, 0]:.2f}, {goals[i, 1]:.2f}) m is {dist[i]:.2f} m from any point with "
               f"clearance >= {p.clearance_min_m} m; move it or lower WalkerParams.clearance_min_m")  # fmt: skip
        raise SimError(msg)
    return np.unique(snapped)


def _polyline_length(xy_m: NDArrayF64) -> float:
    return float(np.linalg.norm(np.diff(xy_m, axis=0), axis=1).sum())


def _direction(xy_m: NDArrayF64, *, at_end: bool) -> NDArrayF64:
    """Unit direction of travel over the first (or last) `_DIRECTION_PROBE_M` of a polyline."""
    pts = xy_m[::-1] if at_end else xy_m
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    probe = np.array([np.interp(min(_DIRECTION_PROBE_M, s[-1]), s, pts[:, i]) for i in (0, 1)])
    d = (probe - pts[0]) * (-1.0 if at_end else 1.0)
    return np.asarray(d / max(float(np.linalg.norm(d)), 1e-12), dtype=np.float64)


def _legs(
    graph: PlanningGraph, grid: OccupancyGrid, goal_nodes: NDArrayInt, start: int, rng: np.random.Generator,
    p: WalkerParams,
) -> Iterator[_Leg]:  # fmt: skip
    """Endless stream of legs from `start`: goal, path, and whether it is cut short to turn back."""
    node, came_from, heading, turn_back = start, start, None, False
    while True:
        cost, pred = graph.shortest_paths(node)
        path = _pick_path(graph, cost, pred, node, goal_nodes, heading, turn_back, came_from, rng, p)
        cut = _uturn_cut(graph, path, rng, p) if rng.random() < p.uturn_prob else None
        if cut is not None:
            path = path[: cut + 1]
        xy = shortcut_path(graph.xy_m[path], grid, min_clearance_m=p.shortcut_clearance_m)
        paused = cut is None and rng.random() < p.pause_prob
        pause_s = float(rng.uniform(*p.pause_s)) if paused else 0.0
        arc_r = float(rng.uniform(*p.uturn_radius_m)) if rng.random() < p.uturn_arc_prob else 0.0
        yield _Leg(xy_m=xy, pause_s=pause_s, arc_radius_m=arc_r)
        came_from, node, heading, turn_back = node, int(path[-1]), _direction(xy, at_end=True), cut is not None


def _pick_path(
    graph: PlanningGraph, cost: NDArrayF64, pred: NDArrayInt, node: int, goal_nodes: NDArrayInt,
    heading: NDArrayF64 | None, turn_back: bool, came_from: int, rng: np.random.Generator, p: WalkerParams,
) -> NDArrayInt:  # fmt: skip
    """Draw a goal, far ones preferred, whose path turns back from `heading` exactly when `turn_back` asks."""
    reachable = goal_nodes[np.isfinite(cost[goal_nodes]) & (goal_nodes != node)]
    if reachable.size == 0:
        x, y = graph.xy_m[node]
        msg = f"the walker at ({x:.2f}, {y:.2f}) m can reach no goal; the free space is split, join it"
        raise SimError(msg)
    far = reachable[np.linalg.norm(graph.xy_m[reachable] - graph.xy_m[node], axis=1) >= p.min_leg_m]
    candidates = far if far.size else reachable
    weight = cost[candidates] ** p.goal_far_power
    for goal in rng.choice(candidates, size=_GOAL_TRIES, p=weight / weight.sum()):  # rejection, cheap walks
        path = node_path(pred, int(goal))
        if heading is None or _turns_back(graph.xy_m[path], heading) == turn_back:
            return path
    if turn_back and came_from != node and np.isfinite(cost[came_from]):
        return node_path(pred, came_from)
    return path


def _turns_back(xy_m: NDArrayF64, heading: NDArrayF64) -> bool:
    return bool(float(_direction(xy_m, at_end=False) @ heading) < math.cos(REVERSAL_RAD))


def _uturn_cut(graph: PlanningGraph, path: NDArrayInt, rng: np.random.Generator, p: WalkerParams) -> int | None:
    """Index along `path` where to stop and turn back: mid-leg, with room around (None if nowhere fits)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(graph.xy_m[path], axis=0), axis=1))])
    ok = ((s >= 0.3 * s[-1]) & (s <= 0.85 * s[-1]) & (s >= 0.5 * p.min_leg_m)
          & (graph.clearance_m[path] >= p.uturn_clearance_m))  # fmt: skip
    return int(rng.choice(np.flatnonzero(ok))) if ok.any() else None


def _uturn_arc(
    end_xy: NDArrayF64, heading: NDArrayF64, next_xy: NDArrayF64, radius_m: float, grid: OccupancyGrid,
    p: WalkerParams,
) -> NDArrayF64 | None:  # fmt: skip
    """A half circle turning back at `end_xy`, on the roomier side, or None if neither side is clear.

    The arc leaves `end_xy` along `heading` and ends 2 r to the side heading back; it then joins the next leg
    at its second vertex. Every point and the joining segment keep `p.shortcut_clearance_m`.
    """
    phi = np.linspace(0.0, math.pi, max(8, math.ceil(math.pi * radius_m / STEP_M)))[1:]
    left = np.array([-heading[1], heading[0]])
    sides = sorted((1.0, -1.0), key=lambda s: -float(grid.clearance_at(end_xy + 2 * radius_m * s * left)))
    for side in sides:
        normal = side * left
        arc = (end_xy + radius_m * normal + radius_m * (np.sin(phi)[:, None] * heading
               - np.cos(phi)[:, None] * normal))  # fmt: skip
        join = segment_min_clearance(grid, arc[-1:], next_xy[1:2])
        if grid.clearance_at(arc).min() >= p.shortcut_clearance_m and join[0] >= p.shortcut_clearance_m:
            return arc
    return None


def _runs(legs: list[_Leg], grid: OccupancyGrid, p: WalkerParams) -> tuple[list[_Run], list[float]]:
    """Join legs into smoothed runs between stops; returns the runs and the pause before each later run."""
    runs: list[_Run] = []
    pauses: list[float] = []
    pieces = [legs[0].xy_m]
    for prev, nxt in itertools.pairwise(legs):
        heading = _direction(prev.xy_m, at_end=True)
        reverses = float(heading @ _direction(nxt.xy_m, at_end=False)) < math.cos(REVERSAL_RAD)
        arc = None
        if reverses and prev.pause_s == 0 and prev.arc_radius_m > 0:
            arc = _uturn_arc(prev.xy_m[-1], heading, nxt.xy_m, prev.arc_radius_m, grid, p)
        if prev.pause_s > 0 or (reverses and arc is None):
            runs.append(_make_run(np.concatenate(pieces), grid, p))
            pauses.append(prev.pause_s)
            pieces = [nxt.xy_m]
        else:
            pieces.extend([arc, nxt.xy_m[1:]] if arc is not None else [nxt.xy_m[1:]])
    runs.append(_make_run(np.concatenate(pieces), grid, p))
    return runs, pauses


def _make_run(xy_m: NDArrayF64, grid: OccupancyGrid, p: WalkerParams) -> _Run:
    samples, s = resample_polyline(xy_m, STEP_M)
    smooth = smooth_within_clearance(samples, grid, sigma_samples=p.smooth_sigma_m / max(s[1], 1e-9),
                                     min_clearance_m=p.root_clearance_m)  # fmt: skip
    # Smoothing shortens corners: resample so that the arc length parameter is the distance walked.
    smooth, s = resample_polyline(smooth, STEP_M)
    yaw, curvature = heading_and_curvature(smooth, max(s[1], 1e-9))
    return _Run(xy_m=smooth, s_m=s, yaw_rad=yaw, curvature=curvature)


def _style_segments(length_m: float, rng: np.random.Generator, p: WalkerParams) -> _Styles:
    """Draw style segments along the route until `length_m` is covered (a crab segment never follows one)."""
    start, speed, code, offset = [], [], [], []
    s, last = 0.0, StyleCode.NORMAL
    while s <= length_m:  # one step per segment, a few dozen per walk
        u = rng.random()
        style = (StyleCode.CRAB if u < p.crab_prob and last != StyleCode.CRAB
                 else StyleCode.VARYING_SPEED if p.crab_prob <= u < p.crab_prob + p.varying_prob
                 else StyleCode.NORMAL)  # fmt: skip
        duration = float(rng.uniform(*p.style_segment_s))
        crab = float(rng.choice([-1.0, 1.0]) * rng.uniform(*p.crab_offset_rad))
        pieces = (_speed_redraws(duration, rng, p) if style == StyleCode.VARYING_SPEED
                  else [(duration, float(rng.uniform(*(p.speed_crab_mps if style == StyleCode.CRAB
                                                        else p.speed_normal_mps))))])  # fmt: skip
        for piece_s, v in pieces:
            start.append(s)
            speed.append(v)
            code.append(int(style))
            offset.append(crab if style == StyleCode.CRAB else 0.0)
            s += piece_s * v
        last = style
    return _Styles(start_m=np.asarray(start), speed_mps=np.asarray(speed), code=np.asarray(code, dtype=np.uint8),
                   offset_rad=np.asarray(offset))  # fmt: skip


def _speed_redraws(duration_s: float, rng: np.random.Generator, p: WalkerParams) -> list[tuple[float, float]]:
    """(duration, target speed) pieces of a varying-speed segment, the speed redrawn every few seconds."""
    pieces: list[tuple[float, float]] = []
    while sum(d for d, _ in pieces) < duration_s:
        pieces.append((float(rng.uniform(*p.speed_redraw_s)), float(rng.uniform(*p.speed_varying_mps))))
    return pieces


def speed_profile(s_m: NDArrayF64, target_mps: NDArrayF64, curvature: NDArrayF64, p: WalkerParams) -> NDArrayF64:
    """Fastest speed along a run from standstill to standstill within the walker's limits.

    The speed is capped by the target, by sqrt(a_lat / |k|) and yaw_rate / |k| in curves, and by the
    acceleration limit forward and backward: v^2(s) <= v^2(s') + 2 a |s - s'|, which reduces to two running
    minima.

    Args:
        s_m: (P,) increasing arc length, metres.
        target_mps: (P,) target speed, m/s.
        curvature: (P,) path curvature, 1/m.
        p: walker parameters.

    Returns:
        (P,) speed, m/s, zero at both ends.
    """
    k = np.maximum(np.abs(curvature), 1e-6)
    v2 = np.minimum(target_mps, np.minimum(np.sqrt(p.lateral_accel_mps2 / k), _path_yaw_rate(p) / k)) ** 2
    v2[[0, -1]] = 0.0
    two_a = 2.0 * p.accel_mps2
    back = s_m[-1] - s_m
    forward = two_a * s_m + np.minimum.accumulate(v2 - two_a * s_m)
    backward = two_a * back + np.minimum.accumulate((v2 - two_a * back)[::-1])[::-1]
    return np.asarray(np.sqrt(np.maximum(np.minimum(v2, np.minimum(forward, backward)), 0.0)), dtype=np.float64)


def _path_yaw_rate(p: WalkerParams) -> float:
    """Yaw-rate budget of turns along the path and on the spot, rad/s (the crab ramps have the rest)."""
    return (1.0 - _CRAB_RAMP_SHARE) * p.yaw_rate_rad_s


def _timeline(runs: list[_Run], pauses: list[float], styles: _Styles, p: WalkerParams) -> _Timeline:
    """Time the runs (speed profiles) and the stops between them (pauses, turns on the spot)."""
    t, s, v, a, yaw_t, yaw, path_s, path_xy = [], [], [], [], [], [], [], []
    t_end, s_end, yaw_end = 0.0, 0.0, None
    for i, run in enumerate(runs):
        run_yaw = run.yaw_rad
        if yaw_end is not None:  # the stop before this run: stand, turning toward the new direction
            run_yaw = run_yaw + 2 * math.pi * round((yaw_end - run_yaw[0]) / (2 * math.pi))
            turn_s = abs(float(run_yaw[0]) - yaw_end) / _path_yaw_rate(p)
            stop_s = max(pauses[i - 1], turn_s + _TURN_MARGIN_S)
            yaw_t.append(t_end + 0.5 * np.array([stop_s - turn_s, stop_s + turn_s]))
            yaw.append(np.array([yaw_end, run_yaw[0]]))
            t_end += stop_s
        run_s = s_end + run.s_m
        speed = speed_profile(run.s_m, styles.speed_mps[styles.index(run_s)], run.curvature, p)
        ds = np.diff(run.s_m)
        run_t = t_end + np.concatenate([[0.0], np.cumsum(2.0 * ds / (speed[:-1] + speed[1:]))])
        t.append(run_t)
        s.append(run_s)
        v.append(speed)
        a.append(np.concatenate([(speed[1:] ** 2 - speed[:-1] ** 2) / (2.0 * ds), [0.0]]))
        yaw_t.append(run_t)
        yaw.append(run_yaw)
        path_s.append(run_s if i == 0 else run_s[1:])  # a run starts where the last one ended
        path_xy.append(run.xy_m if i == 0 else run.xy_m[1:])
        t_end, s_end, yaw_end = float(run_t[-1]), float(run_s[-1]), float(run_yaw[-1])
    return _Timeline(t_s=np.concatenate(t), s_m=np.concatenate(s), v_mps=np.concatenate(v),
                     a_mps2=np.concatenate(a), yaw_t_s=np.concatenate(yaw_t), yaw_rad=np.concatenate(yaw),
                     path_s_m=np.concatenate(path_s), path_xy_m=np.concatenate(path_xy))  # fmt: skip


def _crab_offset(t_s: NDArrayF64, styles: _Styles, timeline: _Timeline, p: WalkerParams) -> NDArrayF64:
    """(N,) torso offset from the direction of motion: full over crab segments, ramping in before and out after.

    Crab segments are separated by at least one other segment lasting longer than two ramps, so the knots
    stay in time order.
    """
    crab = np.flatnonzero(styles.code == StyleCode.CRAB)
    if crab.size == 0:
        return np.zeros_like(t_s)
    ends = np.append(styles.start_m[1:], np.inf)
    t_on, t_off = timeline.time_at(styles.start_m[crab]), timeline.time_at(ends[crab])
    o = styles.offset_rad[crab]
    ramp = np.abs(o) / (_CRAB_RAMP_SHARE * p.yaw_rate_rad_s)
    knot_t = np.stack([t_on - ramp, t_on, t_off, t_off + ramp], axis=1).ravel()
    knot_o = np.stack([np.zeros_like(o), o, o, np.zeros_like(o)], axis=1).ravel()
    return np.interp(t_s, knot_t, knot_o)


def _head_yaw(
    t_s: NDArrayF64, look_rad: NDArrayF64, speed_mps: NDArrayF64, rng: np.random.Generator, p: WalkerParams
) -> NDArrayF64:
    """(N,) head yaw relative to the torso: looking where the walk heads, a smooth sway, glances; soft-limited.

    Args:
        t_s: (N,) uniform frame times, seconds.
        look_rad: (N,) where the walk heads `head_lead_s` ahead, relative to the torso, radians.
        speed_mps: (N,) walking speed (the look term fades out when standing), m/s.
        rng: random generator.
        p: walker parameters.
    """
    dt = float(t_s[1] - t_s[0]) if t_s.size > 1 else 1.0 / 30.0
    sway = p.head_sway_rad * smooth_noise(t_s.size, dt, p.head_sway_time_s, rng)
    # Glances: raised-cosine bumps at Poisson times.
    span = float(t_s[-1] - t_s[0]) if t_s.size > 1 else 0.0
    g = rng.poisson(p.glance_rate_hz * span)
    t0 = rng.uniform(t_s[0], t_s[0] + span, g)
    length = rng.uniform(*p.glance_s, g)
    amplitude = rng.choice([-1.0, 1.0], g) * rng.uniform(*p.glance_rad, g)
    phase = np.clip((t_s[None, :] - t0[:, None]) / length[:, None], 0.0, 1.0)
    glances = (amplitude[:, None] * 0.5 * (1.0 - np.cos(2.0 * math.pi * phase))).sum(axis=0)
    moving = np.clip(speed_mps / 0.5, 0.0, 1.0)
    raw = 0.8 * moving * look_rad + sway + glances
    return np.asarray(p.head_yaw_max_rad * np.tanh(raw / p.head_yaw_max_rad), dtype=np.float64)


def smooth_noise(n: int, dt_s: float, time_s: float, rng: np.random.Generator) -> NDArrayF64:
    """A smooth stationary random process of unit variance: white noise through two first-order lags.

    Args:
        n: number of samples.
        dt_s: sample spacing, seconds.
        time_s: time constant of each lag (the correlation time), seconds.
        rng: random generator.

    Returns:
        (n,) samples, started in the stationary regime (after a burn-in of five time constants).
    """
    alpha = math.exp(-dt_s / time_s)
    burn = int(5 * time_s / dt_s)
    gain = [math.sqrt(1 - alpha**2)]
    out = signal.lfilter(gain, [1.0, -alpha], signal.lfilter(gain, [1.0, -alpha], rng.standard_normal(n + burn)))
    out = out[burn:]
    # Two cascaded unit-variance AR(1) stages have variance (1 + a^2) / (1 - a^2).
    return np.asarray(out / math.sqrt((1 + alpha**2) / (1 - alpha**2)))


def stationary(walk: Walk, *, speed_mps: float = 0.05) -> NDArrayBool:
    """(N,) True on frames where the walker stands (root speed below `speed_mps`, central differences)."""
    v = np.linalg.norm(np.gradient(walk.root_xy_m, walk.t_s, axis=0), axis=1) if walk.t_s.size > 1 else np.zeros(1)
    return np.asarray(v < speed_mps)
