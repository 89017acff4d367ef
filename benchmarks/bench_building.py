"""Generation time and size of the five default Sim-IM buildings (the table in docs/sim/buildings.md).

Run: .venv/bin/python -m benchmarks.bench_building [--repeats 3] [--plans]

Times are the median of `repeats` runs on one core: `build` is plan + grid + mesh (`default_building`),
`cloud` is `surface_cloud` with its defaults. Prints a Markdown table; `--plans` adds a text picture of
each plan (the figures of docs/sim/buildings.md).
"""

import argparse
from functools import partial

import numpy as np

from benchmarks.common import median_time, pin_one_core
from realim.sim.building import DEFAULT_BUILDINGS, Building, SurfacePart, default_building, surface_cloud
from realim.sim.floorplan import PlaceKind, rect_mask
from realim.typing import NDArrayBool, NDArrayF64

COLUMNS = (
    "code", "seed", "walkable m", "free m²", "L/T/X", "halls", "rooms", "dead ends", "pillars", "benches",
    "triangles", "wall boxes", "cloud points", "build s", "cloud s",
)  # fmt: skip


def row(b: Building, n_points: int, build_s: float, cloud_s: float) -> list[str]:
    """One table row of a building's figures."""
    xy = b.grid.cell_centers(np.argwhere(b.grid.free))
    size = xy.max(axis=0) - xy.min(axis=0) + b.grid.resolution_m
    count = {k: len(b.places_of(k)) for k in PlaceKind}
    ltx = "/".join(str(count[k]) for k in (PlaceKind.JUNCTION_L, PlaceKind.JUNCTION_T, PlaceKind.JUNCTION_X))
    values = (
        b.code, b.seed, f"{size[0]:.1f} x {size[1]:.1f}", f"{b.grid.free.sum() * b.grid.resolution_m**2:.0f}", ltx,
        count[PlaceKind.HALL], count[PlaceKind.ROOM], count[PlaceKind.DEAD_END], len(b.plan.pillar_rects_cells),
        len(b.plan.bench_rects_cells), len(b.mesh.faces), int((b.face_part == SurfacePart.WALL).sum()) // 12,
        n_points, f"{build_s:.3f}", f"{cloud_s:.3f}",
    )  # fmt: skip
    return [str(v) for v in values]


PLAN_SYMBOLS = {PlaceKind.JUNCTION_L: "L", PlaceKind.JUNCTION_T: "T", PlaceKind.JUNCTION_X: "X",
                PlaceKind.HALL: "H", PlaceKind.DEAD_END: "E"}  # fmt: skip


def ascii_plan(b: Building, block_m: tuple[float, float] = (1.0, 2.0)) -> str:
    """Text picture of a building, one character per (x, y) block, north up.

    '#' wall or solid, ' ' corridor or hall floor, '·' room floor, 'o' pillar, '=' bench, L/T/X junctions,
    H hall centres, E dead ends.
    """
    g = b.grid
    nx, ny = (round(v / g.resolution_m) for v in block_m)
    h, w = g.shape[0] // ny * ny, g.shape[1] // nx * nx
    origin = (round(g.origin_xy_m[0] / b.plan.cell_m), round(g.origin_xy_m[1] / b.plan.cell_m))

    def share(mask: NDArrayBool) -> NDArrayF64:  # fraction of each block covered
        return np.asarray(mask[:h, :w].reshape(h // ny, ny, w // nx, nx).mean(axis=(1, 3)), dtype=np.float64)

    free = share(g.free)
    chars = np.where(free >= 0.35, " ", "#").astype("<U1")
    chars[(share(rect_mask(b.plan.room_rects_cells, origin, g.shape)) >= 0.5) & (free >= 0.35)] = "·"
    chars[share(rect_mask(b.plan.pillar_rects_cells, origin, g.shape)) > 0] = "o"
    chars[share(rect_mask(b.plan.bench_rects_cells, origin, g.shape)) > 0] = "="
    for place in b.places_of(*PLAN_SYMBOLS):
        r, c = g.cell_of(np.asarray(place.xy_m)) // (ny, nx)
        if r < chars.shape[0] and c < chars.shape[1]:
            chars[r, c] = PLAN_SYMBOLS[place.kind]
    return "\n".join("".join(line).rstrip() for line in chars[::-1])


def main() -> None:
    """Time and describe each default building; print the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--plans", action="store_true", help="also print a text picture of each plan")
    args = parser.parse_args()
    pin_one_core()
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    buildings = []
    for spec in DEFAULT_BUILDINGS:
        build_s, b = median_time(partial(default_building, spec.code), args.repeats)
        cloud_s, cloud = median_time(partial(surface_cloud, b), args.repeats)
        print("| " + " | ".join(row(b, len(cloud.points_map), build_s, cloud_s)) + " |")
        buildings.append(b)
    for b in buildings if args.plans else []:
        print(f"\n{b.code} (seed {b.seed}), 1 m x 2 m per character:\n```\n{ascii_plan(b)}\n```")


if __name__ == "__main__":
    main()
