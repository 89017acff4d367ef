"""The rtabmap database of a simulated recording, written as rtabmap grows it, and the map it has at each moment.

Nodes are added as rtabmap processes them (their keyframe's local grids go into the map at the node's optimised
pose); at the end come the links (neighbours and loop closures, each stored both ways) and a clean shutdown
(optimised poses, the map, an `Info` row with the rig's parameters) or, for a killed rtabmap, none of those.
The release recorded is one per schema generation (`RtabmapRelease`): 0.20.23 (16-bit PNG depth) and 0.21.13
write the 0.20 columns, 0.22.1 adds Data.depth_confidence (NULL: a RealSense gives none), 0.23.8
Admin.dictionary_index; from 0.21 depth is RVL unless PNG is asked for (`Mem/DepthCompressionFormat`).
"""

from dataclasses import replace
from enum import StrEnum, unique
from pathlib import Path
from typing import Final

import numpy as np

from realim.format.maps import OccupancyGrid
from realim.geometry import invert
from realim.raw.rig import RigProfile
from realim.raw.rtabmap.codecs import decode_calibration, encode_calibration
from realim.raw.rtabmap.grid import grid_from_cells, local_grid_in_map, map_from_local_grids
from realim.raw.rtabmap.writer import LinkType, NodeRecord, RtabmapWriter
from realim.sim.slam import PROCESSING_DELAY_S, SlamRun, loop_closures
from realim.typing import NDArrayF32, NDArrayF64

__all__ = ["VERSION_PNG", "VERSION_RVL", "DatabaseRecorder", "RtabmapRelease", "rtabmap_version", "version_tuple"]

_LINK_INFORMATION: Final = np.diag([1e4, 1e4, 1e4, 1e4, 1e4, 1e4])


@unique
class RtabmapRelease(StrEnum):
    """The rtabmap a simulated recording's database comes from, one per schema generation (`--rtabmap-schema`)."""

    V0_20 = "0.20"  # Noetic's last 0.20 release: 0.20 columns, 16-bit PNG depth only
    V0_21 = "0.21"  # Noetic 0.21.10+: 0.20 columns, RVL depth by default
    V0_22 = "0.22"  # + Data.depth_confidence
    V0_23 = "0.23"  # + Admin.dictionary_index (current)

    @property
    def version(self) -> str:
        """The release Admin.version names."""
        return _RELEASES[self]

    @property
    def has_rvl(self) -> bool:
        """Whether it can store depth as RVL (0.21.10+), its default from then on."""
        return self is not RtabmapRelease.V0_20


_RELEASES: Final = {
    RtabmapRelease.V0_20: "0.20.23",
    RtabmapRelease.V0_21: "0.21.13",
    RtabmapRelease.V0_22: "0.22.1",
    RtabmapRelease.V0_23: "0.23.8",
}
VERSION_PNG: Final = RtabmapRelease.V0_20.version
VERSION_RVL: Final = RtabmapRelease.V0_21.version


def rtabmap_version(rvl: bool) -> str:
    """The release of a Noetic recording's database without `--rtabmap-schema`: RVL depth needs 0.21.10+."""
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
        self.version = version_tuple(version)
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
        self.cells_map.append(local_grid_in_map(T_map_base, ground, obstacles))
        # rtabmap serialises camera models with its own version (CameraModel::serialize): this release's
        models = [replace(m, version=self.version) for m in decode_calibration(node.calibration)]
        node = replace(node, calibration=b"".join(encode_calibration(m) for m in models))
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
        return map_from_local_grids(self.cells_map, self.cell_m)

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
