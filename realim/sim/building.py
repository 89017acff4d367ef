"""Procedural buildings of Sim-IM: truth occupancy grid, coloured 3D mesh, places of interest, surface cloud.

`make_building` turns a seeded floor plan (realim.sim.floorplan) into the three views a simulation needs,
all in `map` (z up, metres) and exactly consistent: every wall, pillar and bench edge lies on the grid's cell
lattice. `DEFAULT_BUILDINGS` are five fixed buildings, like Real-IM's five halls. docs/sim/buildings.md
describes what is made and lists the defaults.
"""

from dataclasses import dataclass, field
from enum import IntEnum, unique
from typing import Final

import numpy as np
import trimesh

from realim.errors import SimError
from realim.format.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from realim.format.sequence import PointCloud
from realim.sim.floorplan import FloorPlan, PlaceKind, PlanParams, grow_rects, make_floorplan, rect_mask
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayI8, NDArrayInt, NDArrayU8

# Paint (RGB). Walls take one of a few colours per box, so wall segments differ as in a real building.
WALL_RGB: Final = np.array([[222, 214, 196], [196, 208, 219], [226, 226, 226], [201, 181, 160]], np.uint8)
FLOOR_RGB: Final = np.array([[150, 144, 132], [118, 112, 104]], np.uint8)  # checker of floor tiles
PILLAR_RGB: Final = np.array([96, 110, 128], np.uint8)
BENCH_RGB: Final = np.array([140, 86, 44], np.uint8)
FLOOR_JITTER: Final = 10  # per-tile brightness spread, colour levels

__all__ = [
    "DEFAULT_BUILDINGS", "Building", "BuildingParams", "BuildingSpec", "Place", "PlaceKind", "SurfacePart",
    "box_mesh", "default_building", "face_rgb", "make_building", "mask_boxes", "surface_cloud",
    "top_height_field", "voxel_downsample",
]  # fmt: skip


@unique
class SurfacePart(IntEnum):
    """What a mesh face belongs to (`Building.face_part`)."""

    FLOOR = 0
    WALL = 1
    PILLAR = 2
    BENCH = 3


@dataclass(frozen=True)
class BuildingParams:
    """Parameters of a building: its floor plan and the 3D and grid views of it.

    Attributes:
        plan: floor-plan layout parameters (also fixes the grid cell, `plan.cell_m`).
        wall_height_m: height of walls and pillars (no ceiling is modelled; a camera sim may add one here).
        bench_height_m: height of benches.
        floor_tile_m: floor tile edge (tiles alternate in a checker with slight per-tile variation).
        grid_margin_m: unknown border kept around the building in the grid.
    """

    plan: PlanParams = field(default_factory=PlanParams)
    wall_height_m: float = 2.7
    bench_height_m: float = 0.45
    floor_tile_m: float = 1.0
    grid_margin_m: float = 1.0

    def __post_init__(self) -> None:
        if not 0 < self.bench_height_m < self.wall_height_m:
            msg = (f"building params: need 0 < bench_height_m < wall_height_m, got {self.bench_height_m} "
                   f"and {self.wall_height_m}")  # fmt: skip
            raise SimError(msg)
        if self.floor_tile_m < self.plan.cell_m or self.grid_margin_m < 0:
            msg = "building params: floor_tile_m must be at least one cell and grid_margin_m >= 0"
            raise SimError(msg)


@dataclass(frozen=True)
class Place:
    """A place of interest: a walk goal, or a member of a benchmark subset (e.g. junctions).

    Attributes:
        kind: what the place is.
        xy_m: position on a free cell in `map`, metres (junction or hall centre, room centre, dead-end
            node, door centre).
        radius_m: radius of the free disc around it (the grid's clearance there), metres.
    """

    kind: PlaceKind
    xy_m: tuple[float, float]
    radius_m: float


@dataclass(frozen=True)
class Building:
    """A generated building, all views in `map` (z up, metres).

    Attributes:
        code: short name, e.g. "ha".
        seed: the seed it was generated from; same code, seed and params give identical arrays.
        params: the parameters it was generated with.
        plan: the floor plan (rectangles on the grid's cell lattice).
        grid: truth occupancy: 0 floor, 100 walls (`plan.wall_cells` thick), pillars and benches, -1 the
            solid interior behind walls.
        mesh: floor tiles at z = 0, wall boxes, pillars and benches, with per-face RGBA colours; no ceiling.
        face_part: (F,) uint8 `SurfacePart` of each mesh face.
        places: places of interest.
    """

    code: str
    seed: int
    params: BuildingParams
    plan: FloorPlan
    grid: OccupancyGrid
    mesh: trimesh.Trimesh
    face_part: NDArrayU8
    places: tuple[Place, ...]

    def __post_init__(self) -> None:
        if self.face_part.shape != (len(self.mesh.faces),):
            msg = f"building {self.code!r}: face_part has shape {self.face_part.shape}, expected one per face"
            raise ValueError(msg)

    @property
    def wall_height_m(self) -> float:
        """Height of walls and pillars, metres."""
        return self.params.wall_height_m

    def places_of(self, *kinds: PlaceKind) -> tuple[Place, ...]:
        """The places of the given kinds, in plan order."""
        return tuple(pl for pl in self.places if pl.kind in kinds)


@dataclass(frozen=True)
class BuildingSpec:
    """A default building: code, seed and parameters."""

    code: str
    seed: int
    params: BuildingParams


# The five default buildings, like Real-IM's five halls; docs/sim/buildings.md tabulates them.
DEFAULT_BUILDINGS: Final[tuple[BuildingSpec, ...]] = (
    # ha: office wing, narrow corridors, many small rooms, one pillared hall.
    BuildingSpec("ha", 11, BuildingParams(PlanParams(
        span_m=(64.0, 40.0), lattice_shape=(6, 4), corridor_width_m=(1.6, 2.2), n_halls=1,
        hall_side_m=(10.0, 14.0), room_side_m=(3.0, 5.0), room_tries_per_m=0.6, extra_edges=3))),
    # hb: exhibition building, three big pillared halls on a coarse lattice, wide corridors.
    BuildingSpec("hb", 24, BuildingParams(PlanParams(
        span_m=(66.0, 44.0), lattice_shape=(4, 3), corridor_width_m=(2.4, 3.5), n_halls=3,
        hall_side_m=(12.0, 16.0), hall_pillar_pitch_m=3.2, extra_edges=1, bench_fill=0.7))),
    # hc: dense grid of corridors with many loops: the junction maze (many T and X junctions).
    BuildingSpec("hc", 34, BuildingParams(PlanParams(
        span_m=(70.0, 48.0), lattice_shape=(7, 5), spacing_jitter=0.1, corridor_width_m=(1.6, 2.8),
        n_halls=1, hall_side_m=(9.0, 12.0), extra_edges=9, room_tries_per_m=0.3, bench_fill=1.0))),
    # hd: wide corridors lined with pillars (colonnades) and two pillared halls.
    BuildingSpec("hd", 44, BuildingParams(PlanParams(
        span_m=(62.0, 42.0), lattice_shape=(5, 4), corridor_width_m=(2.8, 3.5), n_halls=2,
        colonnade_min_width_m=2.8, colonnade_pitch_m=4.0, hall_pillar_pitch_m=3.5, extra_edges=4))),
    # he: long, irregular wing: uneven lattice, few loops, long dead-end spurs, big rooms.
    BuildingSpec("he", 55, BuildingParams(PlanParams(
        span_m=(78.0, 42.0), lattice_shape=(6, 3), spacing_jitter=0.35, n_halls=2, extra_edges=1,
        room_side_m=(4.0, 7.0)))),
)  # fmt: skip


def _grid_frame(plan: FloorPlan, margin_m: float) -> tuple[tuple[int, int], tuple[int, int]]:
    """Origin (x, y) lattice cell and (H, W) shape of a grid covering the walls plus a margin."""
    outer = grow_rects(plan.free_rects_cells, plan.wall_cells)
    margin = round(margin_m / plan.cell_m)
    lo = outer[:, :2].min(axis=0) - margin
    hi = outer[:, 2:].max(axis=0) + margin
    return (int(lo[0]), int(lo[1])), (int(hi[1] - lo[1]), int(hi[0] - lo[0]))


@dataclass(frozen=True)
class _Masks:
    """(H, W) rasters of a plan on its grid: structural free space (clutter included), walls, clutter."""

    floor: NDArrayBool
    wall: NDArrayBool
    pillar: NDArrayBool
    bench: NDArrayBool


def _masks(plan: FloorPlan, origin: tuple[int, int], shape: tuple[int, int]) -> _Masks:
    """Rasterise a plan on a grid whose cell (0, 0) is lattice cell `origin` (x, y), of shape (H, W)."""
    free = plan.free_rects_cells
    floor = rect_mask(free, origin, shape)
    walls = rect_mask(grow_rects(free, plan.wall_cells), origin, shape) & ~floor
    pillar = rect_mask(plan.pillar_rects_cells, origin, shape)
    bench = rect_mask(plan.bench_rects_cells, origin, shape)
    return _Masks(floor=floor, wall=walls, pillar=pillar, bench=bench)


def _occupancy(masks: _Masks) -> NDArrayI8:
    """(H, W) int8 truth occupancy: free floor, occupied walls and clutter, unknown elsewhere."""
    data = np.full(masks.floor.shape, UNKNOWN, dtype=np.int8)
    data[masks.floor] = FREE
    data[masks.wall | masks.pillar | masks.bench] = OCCUPIED
    return data


def mask_boxes(mask: NDArrayBool) -> NDArrayInt:
    """Greedy decomposition of a mask into axis-aligned boxes: row runs, merged down identical columns.

    Args:
        mask: (H, W) bool.

    Returns:
        (K, 4) int64 (col0, row0, col1, row1), half-open, disjoint, covering the mask exactly.
    """
    step = np.diff(np.pad(mask, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    row, c0 = np.nonzero(step == 1)
    c1 = np.nonzero(step == -1)[1]  # row-major order pairs each run's end with its start
    order = np.lexsort((row, c1, c0))
    row, c0, c1 = row[order], c0[order], c1[order]
    new = np.ones(row.size, dtype=bool)
    new[1:] = (c0[1:] != c0[:-1]) | (c1[1:] != c1[:-1]) | (row[1:] != row[:-1] + 1)
    first = np.flatnonzero(new)
    last = np.append(first[1:], row.size) - 1
    return np.stack([c0[first], row[first], c1[first], row[last] + 1], axis=1).astype(np.int64)


# Corner k of a box takes hi where the flag is set; faces wind counter-clockwise seen from outside.
_BOX_CORNER_HI: Final = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=bool
)
_BOX_FACES: Final = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
)  # fmt: skip


def box_mesh(rects_xy_m: NDArrayFloat, z0_m: float, z1_m: float) -> tuple[NDArrayF64, NDArrayInt]:
    """Closed axis-aligned boxes over floor rectangles.

    Args:
        rects_xy_m: (K, 4) (x0, y0, x1, y1) footprints in `map`, metres.
        z0_m: bottom height, metres.
        z1_m: top height, metres.

    Returns:
        (8K, 3) vertices, metres, and (12K, 3) int64 faces (outward normals).
    """
    r = np.asarray(rects_xy_m, dtype=np.float64).reshape(-1, 4)
    lo = np.stack([r[:, 0], r[:, 1], np.full(len(r), z0_m)], axis=1)
    hi = np.stack([r[:, 2], r[:, 3], np.full(len(r), z1_m)], axis=1)
    verts = np.where(_BOX_CORNER_HI[None], hi[:, None, :], lo[:, None, :]).reshape(-1, 3)
    faces = (_BOX_FACES[None] + 8 * np.arange(len(r))[:, None, None]).reshape(-1, 3)
    return verts, faces


def _floor_tiles(floor: NDArrayBool, tile: int) -> NDArrayInt:
    """(K, 4) (col0, row0, col1, row1) tiles of `tile` cells, clipped to the grid, that hold floor."""
    h, w = floor.shape
    th, tw = -(-h // tile), -(-w // tile)
    padded = np.zeros((th * tile, tw * tile), dtype=bool)
    padded[:h, :w] = floor
    ti, tj = np.nonzero(padded.reshape(th, tile, tw, tile).any(axis=(1, 3)))
    return np.stack([tj * tile, ti * tile, np.minimum((tj + 1) * tile, w), np.minimum((ti + 1) * tile, h)], 1)


def _quad_mesh(rects_xy_m: NDArrayF64) -> tuple[NDArrayF64, NDArrayInt]:
    """(4K, 3) vertices and (2K, 3) faces of upward-facing quads at z = 0 over (K, 4) rectangles, metres."""
    r = rects_xy_m
    x = r[:, [0, 2, 2, 0]]
    y = r[:, [1, 1, 3, 3]]
    verts = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
    faces = (np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(len(r))[:, None, None]).reshape(-1, 3)
    return verts, faces


def _building_mesh(
    p: BuildingParams, plan: FloorPlan, masks: _Masks, origin: tuple[int, int], rng: np.random.Generator
) -> tuple[trimesh.Trimesh, NDArrayU8]:
    """The coloured mesh and the `SurfacePart` of each face."""
    cell = plan.cell_m

    def grid_rects_m(boxes: NDArrayInt) -> NDArrayF64:  # (col0, row0, col1, row1) -> map metres
        return np.asarray((boxes + np.array([origin[0], origin[1], origin[0], origin[1]])) * cell, np.float64)

    tile = max(1, round(p.floor_tile_m / cell))
    tiles = _floor_tiles(masks.floor, tile)
    checker = FLOOR_RGB[(tiles[:, :2] // tile).sum(axis=1) % 2].astype(np.int64)
    floor_rgb = np.clip(checker + rng.integers(-FLOOR_JITTER, FLOOR_JITTER + 1, (len(tiles), 1)), 0, 255)
    wall_boxes = grid_rects_m(mask_boxes(masks.wall))
    parts = [
        (_quad_mesh(grid_rects_m(tiles)), np.repeat(floor_rgb, 2, axis=0), SurfacePart.FLOOR),
        (box_mesh(wall_boxes, 0.0, p.wall_height_m),
         np.repeat(WALL_RGB[rng.integers(len(WALL_RGB), size=len(wall_boxes))], 12, axis=0), SurfacePart.WALL),
        (box_mesh(plan.rects_m(plan.pillar_rects_cells), 0.0, p.wall_height_m),
         np.tile(PILLAR_RGB, (12 * len(plan.pillar_rects_cells), 1)), SurfacePart.PILLAR),
        (box_mesh(plan.rects_m(plan.bench_rects_cells), 0.0, p.bench_height_m),
         np.tile(BENCH_RGB, (12 * len(plan.bench_rects_cells), 1)), SurfacePart.BENCH),
    ]  # fmt: skip
    offsets = np.cumsum([0] + [len(v) for (v, _), _, _ in parts[:-1]])
    verts = np.concatenate([v for (v, _), _, _ in parts])
    faces = np.concatenate([f + o for ((_, f), _, _), o in zip(parts, offsets, strict=True)])
    rgb = np.concatenate([c for _, c, _ in parts]).astype(np.uint8)
    rgba = np.concatenate([rgb, np.full((len(rgb), 1), 255, dtype=np.uint8)], axis=1)
    face_part = np.concatenate([np.full(len(f), part, dtype=np.uint8) for (_, f), _, part in parts])
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, face_colors=rgba, process=False, validate=False)
    return mesh, face_part


def make_building(code: str, seed: int, *, params: BuildingParams | None = None) -> Building:
    """Generate a building: floor plan, truth occupancy grid, coloured mesh and places of interest.

    Args:
        code: short name recorded with the building (and in sequences made in it).
        seed: seed of all randomness (plan and paint); the code does not enter it.
        params: generator parameters, default `BuildingParams()`.

    Returns:
        The building; the same code, seed and params give identical grid bytes and mesh arrays.

    Raises:
        SimError: the code is empty.
    """
    if not code:
        msg = "make_building: the building code is empty; pass a short name such as 'ha'"
        raise SimError(msg)
    p = params or BuildingParams()
    plan_ss, paint_ss = np.random.SeedSequence(seed).spawn(2)
    plan = make_floorplan(p.plan, np.random.default_rng(plan_ss))
    origin, shape = _grid_frame(plan, p.grid_margin_m)
    masks = _masks(plan, origin, shape)
    grid = OccupancyGrid(
        data=_occupancy(masks),
        resolution_m=plan.cell_m,
        origin_xy_m=(origin[0] * plan.cell_m, origin[1] * plan.cell_m),
    )
    mesh, face_part = _building_mesh(p, plan, masks, origin, np.random.default_rng(paint_ss))
    radius = grid.clearance_at(plan.place_xy_m)
    places = tuple(
        Place(PlaceKind(int(k)), (float(xy[0]), float(xy[1])), float(r))
        for k, xy, r in zip(plan.place_kind, plan.place_xy_m, radius, strict=True)
    )
    return Building(code, seed, p, plan, grid, mesh, face_part, places)


def face_rgb(mesh: trimesh.Trimesh) -> NDArrayU8:
    """(F, 3) uint8 RGB of each face of a building mesh (index it with ray-cast primitive ids).

    Raises:
        SimError: the mesh carries no per-face colours (it was not made by `make_building`).
    """
    visual = mesh.visual
    if not isinstance(visual, trimesh.visual.ColorVisuals) or visual.kind != "face":
        msg = "mesh has no per-face colours; build it with make_building"
        raise SimError(msg)
    return np.asarray(visual.face_colors[:, :3], dtype=np.uint8)


def default_building(index_or_code: int | str) -> Building:
    """One of the five `DEFAULT_BUILDINGS`, by index (0-4) or code ("ha" ... "he").

    Raises:
        SimError: no default building has that index or code.
    """
    codes = [spec.code for spec in DEFAULT_BUILDINGS]
    if isinstance(index_or_code, str):
        if index_or_code not in codes:
            msg = f"no default building {index_or_code!r}; choose one of {', '.join(codes)}"
            raise SimError(msg)
        index_or_code = codes.index(index_or_code)
    if not 0 <= index_or_code < len(DEFAULT_BUILDINGS):
        msg = f"no default building #{index_or_code}; choose 0-{len(DEFAULT_BUILDINGS) - 1}"
        raise SimError(msg)
    spec = DEFAULT_BUILDINGS[index_or_code]
    return make_building(spec.code, spec.seed, params=spec.params)


def top_height_field(building: Building) -> NDArrayF32:
    """Height of the top of what stands on each grid cell, (H, W) float32 metres.

    0 on floor, the bench height on benches, the wall height on walls, pillars and the solid interior.
    """
    grid, plan = building.grid, building.plan
    top = np.where(grid.free, 0.0, building.wall_height_m).astype(np.float32)
    origin = (round(grid.origin_xy_m[0] / plan.cell_m), round(grid.origin_xy_m[1] / plan.cell_m))
    top[rect_mask(plan.bench_rects_cells, origin, grid.shape)] = building.params.bench_height_m
    return top


def voxel_downsample(points: NDArrayFloat, colors: NDArrayU8, voxel_m: float) -> tuple[NDArrayF32, NDArrayU8]:
    """Replace the points in each voxel by their mean (and mean colour), like open3d's voxel_down_sample.

    Args:
        points: (N, 3) points, metres, any frame.
        colors: (N, 3) uint8 RGB.
        voxel_m: voxel edge, metres (voxels aligned to the frame's origin).

    Returns:
        (M, 3) float32 points and (M, 3) uint8 colours, one per occupied voxel, ordered by voxel index.
    """
    if len(points) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    ijk = np.floor(np.asarray(points) / voxel_m).astype(np.int64)
    ijk -= ijk.min(axis=0)
    key = np.ravel_multi_index(ijk.T, tuple(ijk.max(axis=0) + 1))
    _, inverse, count = np.unique(key, return_inverse=True, return_counts=True)

    def mean(values: NDArrayFloat) -> NDArrayF64:
        cols = [np.bincount(inverse, weights=values[:, k], minlength=count.size) for k in range(3)]
        return np.stack(cols, axis=1) / count[:, None]

    return mean(points).astype(np.float32), np.rint(mean(colors.astype(np.float64))).astype(np.uint8)


def surface_cloud(
    building: Building, *, voxel_m: float = 0.05, density_per_m2: float = 40.0, seed: int = 0
) -> PointCloud:
    """Truth point cloud of the visible surfaces: floor, wall faces, pillars and benches, voxel-downsampled.

    Points are drawn uniformly on the mesh faces (Poisson count per face, `density_per_m2` on average);
    those on faces nobody in the building can see are dropped: faces inside walls or against the solid
    interior, wall tops at ceiling height, box bottoms, floor under walls and clutter.

    Args:
        building: the building.
        voxel_m: voxel edge of the downsampling, metres.
        density_per_m2: sampling density before downsampling, points per square metre.
        seed: seed of the sampling; the same building and seed give an identical cloud.

    Returns:
        The cloud in `map`: float32 metres, uint8 RGB (each point takes its face's colour).

    Raises:
        SimError: voxel_m or density_per_m2 is not positive.
    """
    if not (voxel_m > 0 and density_per_m2 > 0):
        msg = f"surface_cloud: voxel_m and density_per_m2 must be > 0, got {voxel_m} and {density_per_m2}"
        raise SimError(msg)
    mesh, rng = building.mesh, np.random.default_rng(seed)
    normal = mesh.face_normals
    below_ceiling = mesh.triangles_center[:, 2] < building.wall_height_m - 1e-6
    candidate = np.flatnonzero((np.abs(normal[:, 2]) < 0.5) | ((normal[:, 2] > 0.5) & below_ceiling))
    face = np.repeat(candidate, rng.poisson(mesh.area_faces[candidate] * density_per_m2))
    u, v = rng.random((2, face.size))
    flip = u + v > 1  # fold the unit square onto the triangle
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    tri = mesh.triangles[face]
    points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    keep = _visible(building, points, normal[face])
    colors = face_rgb(mesh)[face[keep]]
    pts, rgb = voxel_downsample(points[keep], colors, voxel_m)
    return PointCloud(points_map=pts, colors=rgb)


def _visible(building: Building, points: NDArrayF64, normals: NDArrayF64) -> NDArrayBool:
    """(N,) True for surface points that face open space.

    A side-face point must rise above what stands on the cell in front of it; an up-facing point must not be
    covered by what stands on its own cell.

    Args:
        points: (N, 3) points on mesh faces, `map`, metres.
        normals: (N, 3) outward unit normals of their faces.
    """
    grid, top = building.grid, top_height_field(building)
    side = np.abs(normals[:, 2]) < 0.5
    # Probe half a cell in front of side faces; up-facing points probe their own cell.
    probe = points[:, :2] + np.where(side[:, None], normals[:, :2] * 0.5 * grid.resolution_m, 0.0)
    rc = grid.cell_of(probe)
    ok = grid.inside(rc)
    cover = np.full(len(points), np.inf)
    cover[ok] = top[rc[ok, 0], rc[ok, 1]]
    return np.where(side, cover < points[:, 2], cover <= points[:, 2] + 1e-6)
