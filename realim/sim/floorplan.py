"""Seeded procedural floor plans at building scale: a corridor lattice graph, halls, rooms, doors, clutter.

A plan is a set of axis-aligned rectangles on an integer lattice of `cell_m` cells in `map` (cell (i, j)
covers x in [i*cell_m, (i+1)*cell_m)), so the occupancy grid and the mesh built from it agree exactly.
Rectangles are (x0, y0, x1, y1) half-open, in cells. docs/sim/buildings.md describes the generator.
"""

from dataclasses import dataclass
from enum import IntEnum, unique
from typing import Final

import numpy as np

from realim.errors import SimError
from realim.typing import NDArrayBool, NDArrayF64, NDArrayInt, NDArrayU8

# Layout rules that shape every plan (not worth tuning per building).
JAMB_M: Final = 0.3  # door opening to the nearest room corner
CLUTTER_CLEAR_M: Final = 1.0  # a bench or corridor pillar keeps this far from corridor mouths and doors
HALL_PILLAR_CLEAR_M: Final = 1.5  # free lane between a hall wall and its pillars
HALL_GAP_M: Final = 2.0  # free-space gap (walls excluded) between a hall and corridors that do not enter it

__all__ = [
    "FloorPlan", "PlaceKind", "PlanParams", "grow_rects", "make_floorplan", "rect_mask", "rects_overlap",
]  # fmt: skip


@unique
class PlaceKind(IntEnum):
    """Kinds of places of interest (walk goals, benchmark subsets)."""

    JUNCTION_L = 0
    JUNCTION_T = 1
    JUNCTION_X = 2
    HALL = 3
    ROOM = 4
    DEAD_END = 5
    DOOR = 6


def _check_range(name: str, lo_hi: tuple[float, float]) -> None:
    lo, hi = lo_hi
    if not 0 < lo <= hi:
        msg = f"plan params: {name} must be (min, max) with 0 < min <= max, got {lo_hi}"
        raise SimError(msg)


@dataclass(frozen=True)
class PlanParams:
    """Layout parameters of a procedural floor plan; lengths in metres.

    Attributes:
        cell_m: lattice cell edge; every wall, door and clutter edge lies on it (the occupancy grid's cell).
        span_m: (x, y) extent of the corridor lattice, first node centre to last; the walkable area is at
            least this large.
        lattice_shape: (nx, ny) corridor nodes along x and y, at least 2 each.
        spacing_jitter: relative spread of the gaps between lattice lines, in [0, 0.5).
        extra_edges: lattice edges added to the random spanning tree (loops; more T and X junctions).
        corridor_width_m: (min, max) corridor width, drawn per corridor (rounded to 2 cells).
        n_halls: lattice nodes grown into halls (fewer where they do not fit).
        hall_side_m: (min, max) hall side.
        hall_pillar_pitch_m: pitch of the pillar grid in halls; 0 for halls without pillars.
        pillar_side_m: side of a square pillar.
        colonnade_min_width_m: corridors at least this wide get a row of pillars along one wall.
        colonnade_pitch_m: pillar pitch along such a corridor.
        colonnade_gap_m: free gap between the corridor wall and its pillars.
        room_side_m: (min, max) room side.
        room_tries_per_m: candidate rooms per metre of corridor or hall wall (overlapping ones are dropped).
        door_width_m: (min, max) door opening.
        bench_length_m: (min, max) bench length.
        bench_depth_m: bench depth (benches stand against hall walls).
        bench_fill: fraction of the free hall-wall slots that get a bench, in [0, 1].
        wall_m: wall thickness, the occupied band around free space (rooms sit this far from their host).
        outer_margin_m: how far rooms and halls may reach beyond the lattice.
    """

    cell_m: float = 0.05
    span_m: tuple[float, float] = (60.0, 40.0)
    lattice_shape: tuple[int, int] = (5, 4)
    spacing_jitter: float = 0.2
    extra_edges: int = 3
    corridor_width_m: tuple[float, float] = (1.6, 3.5)
    n_halls: int = 2
    hall_side_m: tuple[float, float] = (8.0, 16.0)
    hall_pillar_pitch_m: float = 4.5
    pillar_side_m: float = 0.5
    colonnade_min_width_m: float = 3.0
    colonnade_pitch_m: float = 5.0
    colonnade_gap_m: float = 0.6
    room_side_m: tuple[float, float] = (3.0, 6.0)
    room_tries_per_m: float = 0.4
    door_width_m: tuple[float, float] = (0.9, 1.2)
    bench_length_m: tuple[float, float] = (1.4, 2.4)
    bench_depth_m: float = 0.45
    bench_fill: float = 0.5
    wall_m: float = 0.2
    outer_margin_m: float = 7.0

    def __post_init__(self) -> None:
        for name in ("corridor_width_m", "hall_side_m", "room_side_m", "door_width_m", "bench_length_m"):
            _check_range(name, getattr(self, name))
        if not 0 < self.cell_m <= self.wall_m:
            msg = f"plan params: need 0 < cell_m <= wall_m, got cell_m={self.cell_m}, wall_m={self.wall_m}"
            raise SimError(msg)
        if min(self.lattice_shape) < 2 or min(self.span_m) <= 0:
            msg = f"plan params: lattice_shape {self.lattice_shape} needs >= 2 nodes a side and span_m > 0"
            raise SimError(msg)
        if not 0 <= self.spacing_jitter < 0.5 or not 0 <= self.bench_fill <= 1:
            msg = "plan params: spacing_jitter must be in [0, 0.5) and bench_fill in [0, 1]"
            raise SimError(msg)
        if self.room_side_m[0] < self.door_width_m[1] + 2 * JAMB_M:
            msg = f"plan params: room_side_m min {self.room_side_m[0]} is too small for a door; raise it"
            raise SimError(msg)
        gap_m = min(self.span_m[k] / (self.lattice_shape[k] - 1) for k in (0, 1)) * (1 - self.spacing_jitter)
        if gap_m < self.corridor_width_m[1] + 2 * (self.wall_m + JAMB_M):
            msg = (f"plan params: lattice gaps can shrink to {gap_m:.1f} m, too dense for "
                   f"{self.corridor_width_m[1]} m corridors; use fewer nodes or a larger span_m")  # fmt: skip
            raise SimError(msg)
        if self.pillar_side_m <= 0 or self.bench_depth_m <= 0 or self.extra_edges < 0 or self.n_halls < 0:
            msg = "plan params: pillar_side_m and bench_depth_m must be > 0, extra_edges and n_halls >= 0"
            raise SimError(msg)

    def cells(self, length_m: float | NDArrayF64) -> NDArrayInt:
        """Lengths in metres rounded to whole cells (int64, same shape)."""
        return np.rint(np.asarray(length_m) / self.cell_m).astype(np.int64)


@dataclass(frozen=True)
class FloorPlan:
    """A floor plan on the cell lattice of `map`: free rectangles (corridors, halls, rooms, doors) and clutter.

    Rectangles are (N, 4) int64 (x0, y0, x1, y1), half-open, in cells of `cell_m`; cell (i, j) covers
    x in [i*cell_m, (i+1)*cell_m), y in [j*cell_m, (j+1)*cell_m) of `map`.

    Attributes:
        cell_m: cell edge, metres.
        wall_cells: wall thickness in cells; free space is surrounded by this occupied band.
        node_xy_cells: (N, 2) int64 corridor-lattice node centres (cell corners), cells.
        corridor_nodes: (C, 2) int64 node indices joined by each corridor.
        corridor_half_cells: (C,) int64 half width of each corridor, cells.
        corridor_rects_cells: (C, 4) corridors, running from half a width before one node to half after the other.
        hall_nodes: (Hn,) int64 the node each hall is centred on.
        hall_rects_cells: (Hn, 4) halls.
        room_rects_cells: (R, 4) rooms.
        door_rects_cells: (R, 4) door openings through the wall, door i opening room i.
        pillar_rects_cells: (P, 4) pillars (occupied, full height).
        bench_rects_cells: (B, 4) benches (occupied, low).
        place_kind: (K,) uint8 `PlaceKind` of each place of interest.
        place_xy_m: (K, 2) float64 place positions in `map`, metres, each on a free cell.
    """

    cell_m: float
    wall_cells: int
    node_xy_cells: NDArrayInt
    corridor_nodes: NDArrayInt
    corridor_half_cells: NDArrayInt
    corridor_rects_cells: NDArrayInt
    hall_nodes: NDArrayInt
    hall_rects_cells: NDArrayInt
    room_rects_cells: NDArrayInt
    door_rects_cells: NDArrayInt
    pillar_rects_cells: NDArrayInt
    bench_rects_cells: NDArrayInt
    place_kind: NDArrayU8
    place_xy_m: NDArrayF64

    def __post_init__(self) -> None:
        rects = {"corridor": self.corridor_rects_cells, "hall": self.hall_rects_cells,
                 "room": self.room_rects_cells, "door": self.door_rects_cells,
                 "pillar": self.pillar_rects_cells, "bench": self.bench_rects_cells}  # fmt: skip
        for name, r in rects.items():
            if r.ndim != 2 or r.shape[1] != 4 or np.any(r[:, 2:] <= r[:, :2]):
                msg = f"floor plan: {name} rectangles must be (N, 4) with x0 < x1 and y0 < y1"
                raise ValueError(msg)
        if self.door_rects_cells.shape != self.room_rects_cells.shape:
            msg = "floor plan: every room needs exactly one door"
            raise ValueError(msg)
        if self.place_kind.shape[0] != self.place_xy_m.shape[0]:
            msg = "floor plan: place_kind and place_xy_m differ in length"
            raise ValueError(msg)

    @property
    def free_rects_cells(self) -> NDArrayInt:
        """(F, 4) every free rectangle: corridors, halls, rooms and doors."""
        return np.concatenate(
            [self.corridor_rects_cells, self.hall_rects_cells, self.room_rects_cells, self.door_rects_cells]
        )

    def rects_m(self, rects_cells: NDArrayInt) -> NDArrayF64:
        """(N, 4) plan rectangles (x0, y0, x1, y1) in `map`, metres."""
        return np.asarray(rects_cells * self.cell_m, dtype=np.float64)

    @property
    def corridor_width_m(self) -> NDArrayF64:
        """(C,) corridor widths, metres."""
        return np.asarray(2 * self.corridor_half_cells * self.cell_m, dtype=np.float64)

    @property
    def corridor_ends_xy_m(self) -> NDArrayF64:
        """(C, 2, 2) the two node centres of each corridor in `map`, metres."""
        return np.asarray(self.node_xy_cells[self.corridor_nodes] * self.cell_m, dtype=np.float64)


def rect_mask(rects_cells: NDArrayInt, origin_cells: tuple[int, int], shape: tuple[int, int]) -> NDArrayBool:
    """Rasterise the union of rectangles (a 2D difference array, so cost does not grow with their area).

    Args:
        rects_cells: (N, 4) int (x0, y0, x1, y1), half-open, in lattice cells.
        origin_cells: (x, y) lattice cell of the mask's cell (row 0, col 0).
        shape: (H, W) of the mask; parts of rectangles off the mask are dropped.

    Returns:
        (H, W) bool, True on cells covered by any rectangle; row = y, col = x.
    """
    h, w = shape
    r = np.asarray(rects_cells, dtype=np.int64).reshape(-1, 4)
    x0, x1 = (np.clip(r[:, k] - origin_cells[0], 0, w) for k in (0, 2))
    y0, y1 = (np.clip(r[:, k] - origin_cells[1], 0, h) for k in (1, 3))
    diff = np.zeros((h + 1, w + 1), dtype=np.int32)
    np.add.at(diff, (y0, x0), 1)
    np.add.at(diff, (y0, x1), -1)
    np.add.at(diff, (y1, x0), -1)
    np.add.at(diff, (y1, x1), 1)
    return np.cumsum(np.cumsum(diff, axis=0), axis=1)[:h, :w] > 0


def grow_rects(rects_cells: NDArrayInt, by_cells: int | NDArrayInt) -> NDArrayInt:
    """(N, 4) rectangles grown by `by_cells` on every side (shrunk for negative values)."""
    by = np.asarray(by_cells).reshape(-1, 1)
    grown: NDArrayInt = rects_cells + np.concatenate([-by, -by, by, by], axis=1)
    return grown


def rects_overlap(a_cells: NDArrayInt, b_cells: NDArrayInt) -> NDArrayBool:
    """(N, M) True where half-open rectangle a[i] and b[j] share area; (N, 4) and (M, 4) int cells."""
    a, b = a_cells[:, None, :], b_cells[None, :, :]
    return (a[..., 0] < b[..., 2]) & (b[..., 0] < a[..., 2]) & (a[..., 1] < b[..., 3]) & (b[..., 1] < a[..., 3])


def _lattice_lines(n: int, span_cells: int, jitter: float, rng: np.random.Generator) -> NDArrayInt:
    """(n,) line positions from 0 to span_cells with jittered gaps, cells."""
    gaps = rng.uniform(1 - jitter, 1 + jitter, n - 1)
    lines: NDArrayInt = np.rint(np.concatenate([[0.0], np.cumsum(gaps)]) / gaps.sum() * span_cells).astype(np.int64)
    return lines


def _lattice_edges(nx: int, ny: int) -> NDArrayInt:
    """(E, 2) node index pairs (lower first) of a 4-connected nx x ny lattice, node = j * nx + i."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    along_x = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)
    along_y = np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1)
    return np.concatenate([along_x, along_y])


def _tree_plus_loops(n_nodes: int, edges: NDArrayInt, n_extra: int, rng: np.random.Generator) -> NDArrayBool:
    """(E,) edges kept: a random spanning tree (randomised Kruskal) plus `n_extra` random other edges."""
    parent = list(range(n_nodes))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    keep = np.zeros(len(edges), dtype=bool)
    for e in rng.permutation(len(edges)):  # a few dozen edges: a plain union-find is clearest
        ra, rb = root(int(edges[e, 0])), root(int(edges[e, 1]))
        if ra != rb:
            parent[ra] = rb
            keep[e] = True
    rest = np.flatnonzero(~keep)
    keep[rng.choice(rest, size=min(n_extra, rest.size), replace=False)] = True
    return keep


def _hall_limits(lines: NDArrayInt, margin: int, outer: int) -> NDArrayInt:
    """(n,) largest hall half side at each lattice line that keeps clear of the neighbouring lines, cells."""
    gaps = np.diff(lines) - margin
    before = np.concatenate([[outer], gaps])
    after = np.concatenate([gaps, [outer]])
    limit: NDArrayInt = np.minimum(before, after)
    return limit


def _choose_halls(
    p: PlanParams, xs: NDArrayInt, ys: NDArrayInt, rng: np.random.Generator
) -> tuple[NDArrayInt, NDArrayInt]:
    """Pick nodes to grow into halls: no two on neighbouring nodes, each clear of the corridors around it.

    Returns:
        (Hn,) node indices and (Hn, 2) half sides (x, y), cells.
    """
    nx, ny = len(xs), len(ys)
    margin = int(p.cells(p.corridor_width_m[1] / 2 + HALL_GAP_M + p.wall_m))
    outer = int(p.cells(p.outer_margin_m - p.wall_m))
    lim = np.stack(np.meshgrid(_hall_limits(xs, margin, outer), _hall_limits(ys, margin, outer)), -1)
    lim = lim.reshape(-1, 2)
    half = np.minimum(p.cells(rng.uniform(*p.hall_side_m, (nx * ny, 2)) / 2), lim)
    fits = np.all(half >= p.cells(p.hall_side_m[0] / 2), axis=1)
    chosen: list[int] = []
    for k in rng.permutation(nx * ny):
        if len(chosen) == p.n_halls:
            break
        near = any(max(abs(k % nx - c % nx), abs(k // nx - c // nx)) <= 1 for c in chosen)
        if fits[k] and not near:
            chosen.append(int(k))
    nodes = np.array(chosen, dtype=np.int64)
    return nodes, half[nodes].reshape(-1, 2)


def _room_candidates(
    p: PlanParams, host_rects: NDArrayInt, host_sides: NDArrayInt, rng: np.random.Generator
) -> tuple[NDArrayInt, NDArrayInt]:
    """Random rooms beside host walls, each with a door through the wall into its host.

    Args:
        host_rects: (S, 4) host rectangle per wall side, cells.
        host_sides: (S,) which wall: 0 x-min, 1 x-max, 2 y-min, 3 y-max.

    Returns:
        (n, 4) rooms and (n, 4) doors, cells, in random order.
    """
    along = np.where(host_sides < 2, 1, 0)  # the axis running along the wall
    across = 1 - along
    rows = np.arange(len(host_rects))
    a0, a1 = host_rects[rows, along], host_rects[rows, along + 2]
    count = np.floor((a1 - a0) * p.cell_m * p.room_tries_per_m).astype(np.int64) + 1
    k = np.repeat(rows, count)
    n = k.size
    width, depth = p.cells(rng.uniform(*p.room_side_m, (2, n)))
    door_w = p.cells(rng.uniform(*p.door_width_m, n))
    jamb = int(p.cells(JAMB_M))
    start = np.rint(rng.uniform(a0[k] - width + door_w + 2 * jamb, a1[k] - door_w - 2 * jamb)).astype(np.int64)
    lo = np.maximum(a0[k], start) + jamb
    hi = np.maximum(np.minimum(a1[k], start + width) - jamb - door_w, lo)
    door0 = np.rint(lo + rng.random(n) * (hi - lo)).astype(np.int64)
    sign = np.where(host_sides[k] % 2 == 0, -1, 1)
    face = np.where(sign < 0, host_rects[k, across[k]], host_rects[k, across[k] + 2])
    t = int(p.cells(p.wall_m))
    near, far = face + sign * t, face + sign * (t + depth)
    room, door = np.empty((n, 4), dtype=np.int64), np.empty((n, 4), dtype=np.int64)
    i = np.arange(n)
    room[i, along[k]], room[i, along[k] + 2] = start, start + width
    room[i, across[k]], room[i, across[k] + 2] = np.minimum(near, far), np.maximum(near, far)
    door[i, along[k]], door[i, along[k] + 2] = door0, door0 + door_w
    door[i, across[k]], door[i, across[k] + 2] = np.minimum(face, near), np.maximum(face, near)
    order = rng.permutation(n)
    return room[order], door[order]


def _place_rooms(
    p: PlanParams, taken: NDArrayInt, rooms: NDArrayInt, doors: NDArrayInt, bounds: NDArrayInt
) -> NDArrayBool:
    """Greedily accept candidate rooms that keep a wall's thickness from everything accepted before them.

    Args:
        taken: (T, 4) free rectangles placed already (corridors, halls), cells.
        rooms: (n, 4) candidate rooms in acceptance order; doors: (n, 4) their doors, cells.
        bounds: (4,) the rectangle every room must lie in, cells.

    Returns:
        (n,) True for accepted rooms.
    """
    t = int(p.cells(p.wall_m))
    inside = np.all((rooms[:, :2] >= bounds[:2]) & (rooms[:, 2:] <= bounds[2:]), axis=1)
    grown = grow_rects(rooms, t)
    # Rooms that collide with the fixed layout are dropped in one go; the rest are accepted in turn.
    ok = inside & ~rects_overlap(grown, taken).any(axis=1)
    placed = np.zeros(len(rooms), dtype=bool)
    accepted = np.empty((2 * len(rooms), 4), dtype=np.int64)
    n_acc = 0
    for i in np.flatnonzero(ok):
        if not rects_overlap(grown[i : i + 1], accepted[:n_acc]).any():
            placed[i] = True
            accepted[n_acc : n_acc + 2] = rooms[i], doors[i]
            n_acc += 2
    return placed


def _clear_of(candidates: NDArrayInt, own: NDArrayInt, free: NDArrayInt, clear: int) -> NDArrayBool:
    """(n,) True where a clutter rectangle grown by `clear` cells touches no free rectangle but its own host.

    Args:
        candidates: (n, 4) clutter rectangles; own: (n,) index into `free` of the host of each.
        free: (F, 4) free rectangles (corridors, halls, doors), cells.
    """
    hits = rects_overlap(grow_rects(candidates, clear), free)
    hits[np.arange(len(candidates)), own] = False
    clear_ok: NDArrayBool = hits.sum(axis=1) == 0
    return clear_ok


def _hall_pillars(p: PlanParams, halls: NDArrayInt) -> NDArrayInt:
    """(P, 4) a pillar grid in each hall, symmetric about its centre (kept free) and clear of its walls."""
    if p.hall_pillar_pitch_m <= 0 or len(halls) == 0:
        return np.zeros((0, 4), dtype=np.int64)
    half_pillar = int(p.cells(p.pillar_side_m / 2))
    out = []
    for hall in halls:  # a handful of halls
        centre = (hall[:2] + hall[2:]) / 2
        reach_m = (hall[2:] - hall[:2]) / 2 * p.cell_m - HALL_PILLAR_CLEAR_M - p.pillar_side_m / 2
        n_side = np.floor(reach_m / p.hall_pillar_pitch_m + 0.5).astype(np.int64)
        if np.any(n_side < 1):
            continue
        offsets = [(np.arange(2 * m) - m + 0.5) * p.hall_pillar_pitch_m for m in n_side]
        grid = np.stack(np.meshgrid(*offsets), -1).reshape(-1, 2)
        at = np.rint(centre + grid / p.cell_m).astype(np.int64)
        out.append(np.concatenate([at - half_pillar, at + half_pillar], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 4), dtype=np.int64)


def _colonnades(
    p: PlanParams, node_xy: NDArrayInt, nodes: NDArrayInt, half: NDArrayInt, rng: np.random.Generator
) -> tuple[NDArrayInt, NDArrayInt]:
    """Pillar rows along one wall of the wide corridors.

    Returns:
        (n, 4) candidate pillars, cells, and (n,) index of the corridor each stands in.
    """
    wide = np.flatnonzero(2 * half * p.cell_m >= p.colonnade_min_width_m - 1e-9)
    a, b = node_xy[nodes[wide, 0]], node_xy[nodes[wide, 1]]
    length_m = np.abs(b - a).sum(axis=1) * p.cell_m
    count = np.maximum(np.rint(length_m / p.colonnade_pitch_m), 1).astype(np.int64)
    k = np.repeat(np.arange(wide.size), count)
    frac = (np.arange(k.size) - np.repeat(np.cumsum(count) - count, count) + 0.5) / count[k]
    axis_xy = a[k] + frac[:, None] * (b[k] - a[k])
    along_x = (a[:, 1] == b[:, 1])[k]
    side = rng.choice([-1, 1], size=wide.size)[k]
    offset = side * (half[wide][k] * p.cell_m - p.colonnade_gap_m - p.pillar_side_m / 2) / p.cell_m
    centre = axis_xy + np.stack([np.where(along_x, 0, offset), np.where(along_x, offset, 0)], axis=1)
    at = np.rint(centre).astype(np.int64)
    half_pillar = int(p.cells(p.pillar_side_m / 2))
    return np.concatenate([at - half_pillar, at + half_pillar], axis=1), wide[k]


def _benches(p: PlanParams, halls: NDArrayInt, rng: np.random.Generator) -> tuple[NDArrayInt, NDArrayInt]:
    """Benches against hall walls in random slots, `CLUTTER_CLEAR_M` from the corners.

    Returns:
        (n, 4) candidate benches, cells, and (n,) index of the hall each stands in.
    """
    slot_m = p.bench_length_m[1] + CLUTTER_CLEAR_M
    depth = int(p.cells(p.bench_depth_m))
    out, owner = [], []
    for h, hall in enumerate(halls):  # a handful of halls, four walls each
        for side in range(4):
            along = 1 if side < 2 else 0
            a0, a1 = hall[along] * p.cell_m + CLUTTER_CLEAR_M, hall[along + 2] * p.cell_m - CLUTTER_CLEAR_M
            n_slot = int((a1 - a0) // slot_m)
            length = p.cells(rng.uniform(*p.bench_length_m, n_slot))
            start = p.cells(a0 + np.arange(n_slot) * slot_m + rng.random(n_slot) * (slot_m - length * p.cell_m))
            keep = rng.random(n_slot) < p.bench_fill
            wall = hall[side // 2 + 2 * (side % 2)]
            across0 = wall if side % 2 == 0 else wall - depth
            r = np.empty((n_slot, 4), dtype=np.int64)
            r[:, along], r[:, along + 2] = start, start + length
            r[:, 1 - along], r[:, 3 - along] = across0, across0 + depth
            out.append(r[keep])
            owner.append(np.full(int(keep.sum()), h))
    if not out:
        return np.zeros((0, 4), dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(out), np.concatenate(owner)


def _junction_places(
    node_xy_m: NDArrayF64, nodes: NDArrayInt, along_x: NDArrayBool, halls: NDArrayInt
) -> tuple[NDArrayU8, NDArrayF64]:
    """Junctions (L, T, X by degree and direction) and dead ends at lattice nodes outside halls.

    Args:
        node_xy_m: (N, 2) node positions, metres; nodes: (C, 2) corridor end nodes; along_x: (C,) True for
            corridors along x; halls: (Hn,) hall nodes.

    Returns:
        (K,) uint8 `PlaceKind` and (K, 2) positions in `map`, metres.
    """
    n_nodes = len(node_xy_m)
    deg_x = np.bincount(nodes[along_x].ravel(), minlength=n_nodes)
    deg_y = np.bincount(nodes[~along_x].ravel(), minlength=n_nodes)
    deg = deg_x + deg_y
    kind = np.full(n_nodes, 255, dtype=np.uint8)  # 255: straight corridor or hall, not a place
    kind[deg == 1] = PlaceKind.DEAD_END
    kind[(deg == 2) & (deg_x == 1)] = PlaceKind.JUNCTION_L
    kind[deg == 3] = PlaceKind.JUNCTION_T
    kind[deg == 4] = PlaceKind.JUNCTION_X
    kind[halls] = 255
    at = np.flatnonzero(kind != 255)
    return kind[at], node_xy_m[at]


def make_floorplan(params: PlanParams, rng: np.random.Generator) -> FloorPlan:
    """Generate a floor plan: corridors on a jittered lattice graph, halls, rooms with doors, pillars, benches.

    The corridor graph is a random spanning tree of an nx x ny lattice plus `extra_edges` loops, so every
    corridor, hall and room is reachable. Node degree makes L, T and X junctions; leaves are dead ends unless
    grown into halls. Rooms sit a wall's thickness from a corridor's long side or a hall, opened by a door.

    Args:
        params: layout parameters.
        rng: the only source of randomness; the same generator state gives the same plan.

    Returns:
        The plan, with the lattice's first node at the `map` origin.
    """
    p = params
    nx, ny = p.lattice_shape
    span = p.cells(np.asarray(p.span_m))
    xs = _lattice_lines(nx, int(span[0]), p.spacing_jitter, rng)
    ys = _lattice_lines(ny, int(span[1]), p.spacing_jitter, rng)
    node_xy = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    edges = _lattice_edges(nx, ny)
    nodes = edges[_tree_plus_loops(nx * ny, edges, p.extra_edges, rng)]
    lo_half, hi_half = (int(v) for v in p.cells(np.asarray(p.corridor_width_m) / 2))
    half = rng.integers(lo_half, hi_half + 1, len(nodes))
    a, b = node_xy[nodes[:, 0]], node_xy[nodes[:, 1]]
    corridors = np.concatenate([np.minimum(a, b) - half[:, None], np.maximum(a, b) + half[:, None]], axis=1)
    hall_nodes, hall_half = _choose_halls(p, xs, ys, rng)
    halls = np.concatenate([node_xy[hall_nodes] - hall_half, node_xy[hall_nodes] + hall_half], axis=1)

    # Rooms on the long sides of corridors and on every side of halls.
    along_x = a[:, 1] == b[:, 1]
    host_rects = np.concatenate([np.repeat(corridors, 2, axis=0), np.repeat(halls, 4, axis=0)])
    corridor_sides = np.where(along_x[:, None], [2, 3], [0, 1]).ravel()
    host_sides = np.concatenate([corridor_sides, np.tile(np.arange(4), len(halls))])
    rooms, doors = _room_candidates(p, host_rects, host_sides, rng)
    outer = int(p.cells(p.outer_margin_m))
    bounds = np.array([-outer, -outer, span[0] + outer, span[1] + outer])
    placed = _place_rooms(p, np.concatenate([corridors, halls]), rooms, doors, bounds)
    rooms, doors = rooms[placed], doors[placed]

    # Clutter keeps clear of corridor mouths and doors; the free rectangles it may not approach:
    clear = int(p.cells(CLUTTER_CLEAR_M))
    hosts = np.concatenate([corridors, halls, doors])
    colonnade, col_owner = _colonnades(p, node_xy, nodes, half, rng)
    bench, bench_owner = _benches(p, halls, rng)
    pillars = np.concatenate([_hall_pillars(p, halls), colonnade[_clear_of(colonnade, col_owner, hosts, clear)]])
    benches = bench[_clear_of(bench, len(corridors) + bench_owner, hosts, clear)]

    node_xy_m = node_xy.astype(np.float64) * p.cell_m
    j_kind, j_xy = _junction_places(node_xy_m, nodes, along_x, hall_nodes)
    centre_m = [(r[:, :2] + r[:, 2:]) / 2 * p.cell_m for r in (halls, rooms, doors)]
    kinds = (PlaceKind.HALL, PlaceKind.ROOM, PlaceKind.DOOR)
    place_kind = np.concatenate(
        [j_kind] + [np.full(len(c), k, dtype=np.uint8) for c, k in zip(centre_m, kinds, strict=True)]
    )
    return FloorPlan(
        cell_m=p.cell_m,
        wall_cells=int(p.cells(p.wall_m)),
        node_xy_cells=node_xy,
        corridor_nodes=nodes,
        corridor_half_cells=half,
        corridor_rects_cells=corridors,
        hall_nodes=hall_nodes,
        hall_rects_cells=halls,
        room_rects_cells=rooms,
        door_rects_cells=doors,
        pillar_rects_cells=pillars,
        bench_rects_cells=benches,
        place_kind=place_kind.astype(np.uint8),
        place_xy_m=np.concatenate([j_xy, *centre_m]),
    )
