"""The rtabmap database of a simulated recording, written as rtabmap grows it, and the map it has at each moment.

Nodes are added as rtabmap processes them (their keyframe's local grids go into the map at the node's optimised
pose); at the end come the links (neighbours and loop closures, each stored both ways) and a clean shutdown
(optimised poses, the map, an `Info` row with the rig's parameters) or, for a killed rtabmap, none of those.
The schema is 0.20's; the release recorded is 0.20.23 (16-bit PNG depth) or 0.21.13 (RVL depth).
"""

from pathlib import Path
from typing import Final

import numpy as np

from realim.format.maps import OccupancyGrid
from realim.geometry import invert, transform_points
from realim.raw.rig import RigProfile
from realim.raw.rtabmap.grid import grid_from_cells
from realim.raw.rtabmap.writer import LinkType, NodeRecord, RtabmapWriter
from realim.sim.slam import PROCESSING_DELAY_S, SlamRun, loop_closures
from realim.typing import NDArrayF32, NDArrayF64

__all__ = ["VERSION_PNG", "VERSION_RVL", "DatabaseRecorder", "rtabmap_version", "version_tuple"]

VERSION_PNG: Final = "0.20.23"  # Noetic's last 0.20 release: 16-bit PNG depth
VERSION_RVL: Final = "0.21.13"  # Noetic 0.21.10+: RVL depth
OBSTACLE_SHARE: Final = 0.5  # a cell is occupied when at least half the keyframes that saw it saw an obstacle
_LINK_INFORMATION: Final = np.diag([1e4, 1e4, 1e4, 1e4, 1e4, 1e4])


def rtabmap_version(rvl: bool) -> str:
    """The rtabmap release a recording's database claims: RVL depth needs 0.21.10+."""
    return VERSION_RVL if rvl else VERSION_PNG


def version_tuple(version: str) -> tuple[int, int, int]:
    """'0.20.23' -> (0, 20, 23)."""
    a, b, c = (int(v) for v in version.split("."))
    return a, b, c


class DatabaseRecorder:
    """One recording's rtabmap database while it is being written.

    Args:
        path: the database file to create.
        version: rtabmap release (`rtabmap_version`).
        cell_m: grid cell size (`Grid/CellSize`), metres.
        rng: randomness of the per-node timing statistics.
    """

    def __init__(self, path: Path, version: str, cell_m: float, rng: np.random.Generator) -> None:
        self.writer = RtabmapWriter(path, version)
        self.cell_m = cell_m
        self.rng = rng
        self.cells_map: list[tuple[NDArrayF64, NDArrayF64]] = []  # each node's (ground, obstacle) xy in `map`

    @property
    def path(self) -> Path:
        """The database file."""
        return self.writer.path

    def add_node(self, node: NodeRecord, cells_base: tuple[NDArrayF32, NDArrayF32], T_map_base: NDArrayF64) -> None:
        """rtabmap processes a node: its record and statistics, and its local grid joins the map.

        Args:
            node: the node (id from 1, in order).
            cells_base: (G, 3) floor and (O, 3) obstacle cell centres of its local grid in `base_link`, metres.
            T_map_base: (4, 4) its optimised pose.
        """
        ground, obstacles = cells_base
        self.cells_map.append(
            (transform_points(T_map_base, ground)[:, :2], transform_points(T_map_base, obstacles)[:, :2])
        )
        self.writer.add_node(node, processed_s=node.stamp_s + PROCESSING_DELAY_S)
        self.writer.add_statistics(
            node.id,
            node.stamp_s,
            {
                "Loop/Id/": 0.0,
                "Memory/Working_memory_size/": float(node.id),
                "Timing/Total/ms": 35.0 + 10.0 * self.rng.random(),
            },
        )

    def grid(self) -> OccupancyGrid:
        """The map rtabmap has now: every node added so far at its optimised pose (none yet: one unknown cell)."""
        if not self.cells_map:
            return grid_from_cells(np.zeros((0, 2)), np.zeros((1, 2)), self.cell_m)
        ground = np.concatenate([g for g, _ in self.cells_map])
        obstacles = np.concatenate([o for _, o in self.cells_map])
        return grid_from_cells(ground, obstacles, self.cell_m, min_obstacle_share=OBSTACLE_SHARE)

    def close(self, slam: SlamRun, rig: RigProfile, *, clean: bool, rvl: bool, closed_s: float) -> Path:
        """Write the links, then shut down cleanly (optimised poses, map, parameters) or as a killed rtabmap.

        Args:
            slam: the nodes' odometry and optimised poses.
            rig: rtabmap parameters for `Info`.
            clean: False: no `Admin.opt_*`, no `Info` row.
            rvl: depth was stored as RVL (`Mem/DepthCompressionFormat`).
            closed_s: time of the shutdown, seconds since epoch.

        Returns:
            The database file.
        """
        db, info = self.writer, _LINK_INFORMATION
        odom, opt = slam.T_odom_base_key, slam.T_map_base_key
        n = opt.shape[0]
        for a in range(n - 1):
            rel = invert(odom[a]) @ odom[a + 1]
            db.add_link(a + 1, a + 2, LinkType.NEIGHBOR, rel, info)
            db.add_link(a + 2, a + 1, LinkType.NEIGHBOR, invert(rel), info)
        for b, a in loop_closures(slam):
            rel = invert(opt[b]) @ opt[a]
            db.add_link(b + 1, a + 1, LinkType.GLOBAL_CLOSURE, rel, info)
            db.add_link(a + 1, b + 1, LinkType.GLOBAL_CLOSURE, invert(rel), info)
        if not clean:
            db.close_unclean()
            return self.path
        params = dict(rig.rtabmap_parameters)
        if rvl:
            params["Mem/DepthCompressionFormat"] = ".rvl"
        db.close_clean(
            opt_ids=np.arange(1, n + 1),
            T_map_base=opt,
            grid=self.grid(),
            parameters=params,
            closed_s=closed_s,
            memory=(n, n),
        )
        return self.path
