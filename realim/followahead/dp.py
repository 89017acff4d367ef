"""The DP follow-ahead planner: dynamic programming over a value table of robot states x time (the paper's
supplementary A), with the Pixels-Per-Area view cost and a collision cost, on a lattice centred on the robot.

States are (x, y, yaw) on a lattice of `cell_m` cells, `2 half_cells + 1` per side around the robot's position,
and `yaw_bins` headings; stages are `stage_frames` protocol frames apart, up to the forecast's horizon. A move
turns by up to `dk_max` yaw bins, then drives up to `n_max` cells along the new heading, both the most the base's
limits allow in a stage, so every lattice move is one the robot can drive. Its cost at each stage is

    L = d / max(cos g, cos_floor) + near_weight * max(0, d_fit - cell_m / 2 - d)
        + fov_weight * max(min(1, (1 - cos b) / (1 - cos fov)), [person hidden])
        + collision_cost * [footprint on a blocked cell]

with d the optical centre's distance to the person's root, g the angle between the person's heading and the
direction from them to the camera (the PPA term: 0 when the camera faces their front), b the person's bearing
off the optical axis, fov the horizontal field of view, [person hidden] 1 where a wall stands between the cell and
the person or they are beyond `sight_range_m`, and d_fit the least distance at which a person of
`person_height_m` is imaged head to foot (less half a cell: the nearest lattice cell beyond a limit lies on
average half a cell past it). Moves whose cells along the way are blocked are not allowed.

The value table is updated backward with array shifts (one slice per heading and distance, then a roll over the
yaw axis for the turns), so a plan costs a few milliseconds; the robot drives the first move for one protocol
frame and plans again.
"""

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numpy as np

from realim.followahead.robot import FreeSpace, RobotModel
from realim.followahead.view import ViewModel
from realim.geometry import wrap_angle
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = ["DPParams", "Lattice", "Plan", "build_lattice", "plan_dp", "sight_masks", "stage_costs"]

_INF: Final = np.float32(np.inf)


@dataclass(frozen=True)
class DPParams:
    """The DP's lattice and cost weights (the paper states none of them).

    Attributes:
        cell_m: lattice cell, metres.
        half_cells: cells either side of the robot: the lattice is (2 half_cells + 1)^2 cells.
        yaw_bins: headings.
        stage_frames: protocol frames per stage (2 at 5 Hz: 0.4 s).
        cos_floor: least cosine of the PPA angle (a person seen from the side or back costs d / cos_floor).
        fov_weight: cost of losing the person: hidden by a wall, beyond the range, or a whole field of view off
            the optical axis (0 on the axis, rising with 1 - cos of the bearing in between: a quarter of it at the
            image's edge, so the planner keeps the person centred).
        near_weight_per_m: cost per metre closer than the head-to-foot distance.
        collision_cost: the collision cost weight (lambda_col) of a state whose footprint is blocked.
        person_height_m: the height that sets the head-to-foot distance.
        sight_range_m: farther than this the person counts as lost (the rear D435's depth range), metres.
        sight_stride: walls are checked from every this many lattice cells (each cell takes its block's answer).
        wall_margin_m: room a lattice state keeps beyond the footprint check's, metres: the lattice checks its moves
            at lattice points only, so a state that just passes the check could have blocked points on the way
            (the robot's safety layer would then stop it where the planner keeps asking for the same move).
    """

    cell_m: float = 0.2
    half_cells: int = 20
    yaw_bins: int = 24
    stage_frames: int = 2
    cos_floor: float = 0.25
    fov_weight: float = 20.0
    near_weight_per_m: float = 20.0
    collision_cost: float = 1000.0
    person_height_m: float = 1.75
    sight_range_m: float = 6.0
    sight_stride: int = 2
    wall_margin_m: float = 0.05


@dataclass(frozen=True)
class Lattice:
    """What the planner precomputes once per robot, camera and rate. Value tables are laid out (K, S, S): heading,
    then cell along map x, then along map y, cells relative to the robot.

    Attributes:
        params: the DP's settings.
        offsets_m: (S, S, 2) cell centres relative to the robot, metres (axis 0 along map x, axis 1 along y).
        yaw_rad: (K,) the headings.
        shifts: (K, n_max + 1, 2) int cell offsets of driving 0..n_max cells along each heading.
        dk_max: most yaw bins turned per stage.
        dt_stage_s: time between stages, seconds.
        cam_x_m: (K, S, S) float32 the optical centre's x relative to the robot, per state, metres.
        cam_y_m: (K, S, S) float32 likewise y.
        axis_xy: (K, 2) the optical axis in the floor plane, per heading (unit).
        half_fov_rad: half the horizontal field of view.
        fit_m: the head-to-foot distance d_fit, metres.
    """

    params: DPParams
    offsets_m: NDArrayF64
    yaw_rad: NDArrayF64
    shifts: NDArrayInt
    dk_max: int
    dt_stage_s: float
    cam_x_m: NDArrayF32
    cam_y_m: NDArrayF32
    axis_xy: NDArrayF32
    half_fov_rad: float
    fit_m: float

    @property
    def n_max(self) -> int:
        """Most cells driven per stage."""
        return int(self.shifts.shape[1] - 1)

    @cached_property
    def moves(self) -> tuple[tuple[tuple[int, int], ...], ...]:
        """`shifts` as Python ints, [k][n] -> (di, dj): the inner loops index it thousands of times a plan."""
        return tuple(tuple((int(di), int(dj)) for di, dj in row) for row in self.shifts)

    @property
    def side(self) -> int:
        """Cells per side, S."""
        return int(self.offsets_m.shape[0])


@dataclass(frozen=True)
class Plan:
    """A plan from the robot's pose.

    Attributes:
        v_mps: the first move's speed.
        w_rad_s: the turn rate that reaches the first move's heading in one stage (within the limit).
        poses: (T + 1, 3) the planned lattice poses (x, y, yaw) in `map`, the first the robot's own.
        cost: the plan's total cost (inf if every move from here is blocked).
    """

    v_mps: float
    w_rad_s: float
    poses: NDArrayF64
    cost: float


def build_lattice(params: DPParams, robot: RobotModel, view: ViewModel, frame_dt_s: float) -> Lattice:
    """The lattice for a robot and camera at a protocol rate (moves within the robot's limits)."""
    dt = params.stage_frames * frame_dt_s
    n_max = math.floor(robot.v_max_mps * dt / params.cell_m + 1e-9)
    dk_max = math.floor(robot.w_max_rad_s * dt / (2 * math.pi / params.yaw_bins) + 1e-9)
    yaw = np.arange(params.yaw_bins) * (2 * math.pi / params.yaw_bins)
    n = np.arange(n_max + 1)
    shifts = np.rint(n[None, :, None] * np.stack([np.cos(yaw), np.sin(yaw)], -1)[:, None, :]).astype(np.int64)
    side = np.arange(-params.half_cells, params.half_cells + 1) * params.cell_m
    offsets = np.stack(np.meshgrid(side, side, indexing="ij"), axis=-1)
    c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
    mx, my = view.mount_xy_m
    axis = np.stack([np.cos(yaw + view.axis_yaw_rad), np.sin(yaw + view.axis_yaw_rad)], axis=-1)
    return Lattice(
        params=params,
        offsets_m=offsets,
        yaw_rad=yaw.astype(np.float64),
        shifts=shifts,
        dk_max=dk_max,
        dt_stage_s=dt,
        cam_x_m=(offsets[None, :, :, 0] + c * mx - s * my).astype(np.float32),
        cam_y_m=(offsets[None, :, :, 1] + s * mx + c * my).astype(np.float32),
        axis_xy=axis.astype(np.float32),
        half_fov_rad=view.half_fov_rad,
        fit_m=view.fit_distance_m(params.person_height_m),
    )


def sight_masks(lattice: Lattice, view: ViewModel, centre_xy_m: NDArrayFloat, person_xy_m: NDArrayFloat) -> NDArrayBool:
    """(T, S, S) True where the person at each stage is within range and in sight of the lattice cell (no wall
    between, floor plane, on the view's pooled map), checked from every `sight_stride`-th cell."""
    p, side = lattice.params, lattice.side
    sub = lattice.offsets_m[:: p.sight_stride, :: p.sight_stride] + np.asarray(centre_xy_m, dtype=np.float64)
    pts = sub.reshape(-1, 2)
    person = np.asarray(person_xy_m, dtype=np.float64)
    near = np.linalg.norm(pts[None] - person[:, None], axis=-1) <= p.sight_range_m  # (T, P)
    stage, cell = np.nonzero(near)
    out = np.zeros(near.shape, dtype=bool)
    out[stage, cell] = view.clear_between(pts[cell], person[stage], coarse=True)
    blocks = out.reshape(person.shape[0], *sub.shape[:2])
    full = np.repeat(np.repeat(blocks, p.sight_stride, axis=1), p.sight_stride, axis=2)
    return full[:, :side, :side]


def stage_costs(
    lattice: Lattice,
    centre_xy_m: NDArrayFloat,
    person_xy_m: NDArrayFloat,
    person_yaw_rad: NDArrayFloat,
    sight: NDArrayBool,
) -> NDArrayF32:
    """The view cost of every lattice state at every stage (collisions not included).

    Args:
        lattice: the lattice.
        centre_xy_m: (2,) the robot's position, the lattice's centre, in `map`.
        person_xy_m: (T, 2) the person's root at each stage, `map`, metres.
        person_yaw_rad: (T,) their heading (facing) at each stage, `map`.
        sight: (T, S, S) `sight_masks`.

    Returns:
        (T, K, S, S) float32 costs.
    """
    p = lattice.params
    rel = (np.asarray(person_xy_m, dtype=np.float64) - np.asarray(centre_xy_m, dtype=np.float64)).astype(np.float32)
    yaw = np.asarray(person_yaw_rad, dtype=np.float64)
    ax, ay = lattice.axis_xy[:, 0, None, None], lattice.axis_xy[:, 1, None, None]
    # the off-axis term in cosines (no arccos per state): 0 on the axis, fov_weight from twice the half field of view
    off_scale = 1.0 - math.cos(2 * lattice.half_fov_rad)
    # lattice cells lie every cell_m: the nearest allowed cell is on average half a cell beyond the limit
    near = np.float32(lattice.fit_m - 0.5 * p.cell_m)
    out = np.empty((rel.shape[0], *lattice.cam_x_m.shape), dtype=np.float32)
    for t in range(rel.shape[0]):  # per stage: a dozen operations on (K, S, S)
        dx, dy = rel[t, 0] - lattice.cam_x_m, rel[t, 1] - lattice.cam_y_m  # camera -> person
        d = np.maximum(np.sqrt(dx * dx + dy * dy), np.float32(1e-3))  # sqrt: far faster than hypot here
        cos_g = -(dx * np.float32(math.cos(yaw[t])) + dy * np.float32(math.sin(yaw[t]))) / d
        cos_b = (dx * ax + dy * ay) / d
        cost = d / np.maximum(cos_g, np.float32(p.cos_floor))
        off_axis = np.minimum((np.float32(1.0) - cos_b) * np.float32(1.0 / off_scale), np.float32(1.0))
        cost += np.float32(p.fov_weight) * np.where(sight[t][None], off_axis, np.float32(1.0))
        cost += np.float32(p.near_weight_per_m) * np.maximum(near - d, 0.0)
        out[t] = cost
    return out


def _blocked_moves(lattice: Lattice, clear: NDArrayBool) -> NDArrayF32:
    """(K, n_max + 1, S, S) 0 where driving n cells along heading k from a cell crosses only clear cells on the
    lattice (every cell on the way, the end included), inf where not (or where it leaves the lattice)."""
    n_max, side = lattice.n_max, lattice.side
    pad = np.zeros((side + 2 * n_max, side + 2 * n_max), dtype=bool)
    pad[n_max : n_max + side, n_max : n_max + side] = clear
    ok = np.ones((lattice.yaw_rad.size, n_max + 1, side, side), dtype=bool)
    for k, row in enumerate(lattice.moves):
        for n in range(1, n_max + 1):
            di, dj = row[n][0] + n_max, row[n][1] + n_max
            ok[k, n] = ok[k, n - 1] & pad[di : di + side, dj : dj + side]
    return np.where(ok, np.float32(0.0), _INF)


def _best_next(lattice: Lattice, value: NDArrayF32, blocked: NDArrayF32) -> NDArrayF32:
    """min over moves of the next stage's value: turn by up to dk_max bins, then drive 0..n_max cells.

    Args:
        value: (K, S, S) the next stage's value.
        blocked: `_blocked_moves`.

    Returns:
        (K, S, S) the best value reachable from each state.
    """
    n_max, side = lattice.n_max, lattice.side
    pad = np.full((value.shape[0], side + 2 * n_max, side + 2 * n_max), _INF)
    pad[:, n_max : n_max + side, n_max : n_max + side] = value
    drive = value.copy()
    for k, row in enumerate(lattice.moves):
        for n in range(1, n_max + 1):
            di, dj = row[n][0] + n_max, row[n][1] + n_max
            np.minimum(drive[k], pad[k, di : di + side, dj : dj + side] + blocked[k, n], out=drive[k])
    out = drive.copy()
    for dk in range(1, lattice.dk_max + 1):  # turning by dk first: heading k + dk's drive
        np.minimum(out, np.roll(drive, -dk, axis=0), out=out)
        np.minimum(out, np.roll(drive, dk, axis=0), out=out)
    return out


def plan_dp(
    lattice: Lattice,
    view: ViewModel,
    free: FreeSpace,
    robot: RobotModel,
    pose: NDArrayFloat,
    person_xy_m: NDArrayFloat,
    person_yaw_rad: NDArrayFloat,
) -> Plan:
    """Plan from the robot's pose against the person's future (a forecast or the truth).

    Args:
        lattice: the lattice.
        view: the rear camera in the building (walls hide the person).
        free: the footprint check on the building's map.
        robot: the base's limits.
        pose: (3,) the robot's (x, y, yaw) in `map`.
        person_xy_m: (T, 2) the person's root at stages 1..T, `map`, metres.
        person_yaw_rad: (T,) their heading at those stages.
    """
    p = lattice.params
    centre = np.asarray(pose[:2], dtype=np.float64)
    clear = free.clear(centre + lattice.offsets_m, extra_m=p.wall_margin_m)
    blocked = _blocked_moves(lattice, clear)
    costs = stage_costs(lattice, centre, person_xy_m, person_yaw_rad, sight_masks(lattice, view, centre, person_xy_m))
    costs += np.where(clear, np.float32(0.0), np.float32(p.collision_cost))[None, None]
    values = [costs[-1]]
    for t in range(costs.shape[0] - 2, -1, -1):
        values.append(costs[t] + _best_next(lattice, values[-1], blocked))
    values.reverse()  # values[t]: cost to go from stage t + 1
    k_count = lattice.yaw_rad.size
    state = (round(float(pose[2]) / (2 * math.pi / k_count)) % k_count, p.half_cells, p.half_cells)
    poses, first, total = [np.asarray(pose, dtype=np.float64)], (0, 0), 0.0
    for t, value in enumerate(values):  # roll the policy forward: 25 moves a stage
        best, choice = np.inf, (state, 0, 0)
        k, i, j = state
        for dk in range(-lattice.dk_max, lattice.dk_max + 1):
            k2 = (k + dk) % k_count
            for n in range(lattice.n_max + 1):
                if blocked[k2, n, i, j] == 0.0:
                    di, dj = lattice.moves[k2][n]
                    cand = float(value[k2, i + di, j + dj])
                    if cand < best:
                        best, choice = cand, ((k2, i + di, j + dj), dk, n)
        if t == 0:
            first, total = (choice[1], choice[2]), best
        state = choice[0]
        xy = centre + lattice.offsets_m[state[1], state[2]]
        poses.append(np.array([xy[0], xy[1], wrap_angle(lattice.yaw_rad[state[0]])]))
    dk, n = first
    k0 = round(float(pose[2]) / (2 * math.pi / k_count))
    target = (k0 + dk) * (2 * math.pi / k_count)
    w = float(wrap_angle(target - float(pose[2]))) / lattice.dt_stage_s
    v, w = robot.clip(n * p.cell_m / lattice.dt_stage_s, w)
    return Plan(v_mps=v, w_rad_s=w, poses=np.stack(poses), cost=total)
