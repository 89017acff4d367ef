"""Writing rtabmap databases in rtabmap's own schemas (0.20, 0.22, 0.23: the one of the release named), as the
Sim-IM rig's rtabmap node would.

A clean shutdown writes Admin.opt_ids / opt_poses / opt_map and an Info row with the parameters; an unclean
one (killed, crashed) leaves them out, exactly as rtabmap does.
"""

import datetime
import sqlite3
from dataclasses import dataclass
from enum import IntEnum, unique
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from realim.format.maps import OccupancyGrid
from realim.io import refuse_existing
from realim.raw.rtabmap.codecs import compress_data, compress_string, encode_transform
from realim.raw.rtabmap.schema import SchemaGeneration, parse_version, schema_sql
from realim.typing import NDArrayF64

__all__ = ["LinkType", "NodeRecord", "RtabmapWriter"]


@unique
class LinkType(IntEnum):
    """rtabmap Link.type (corelib Link.h)."""

    NEIGHBOR = 0
    GLOBAL_CLOSURE = 1
    LOCAL_SPACE_CLOSURE = 2
    LOCAL_TIME_CLOSURE = 3
    USER_CLOSURE = 4
    VIRTUAL_CLOSURE = 5
    NEIGHBOR_MERGED = 6
    POSE_PRIOR = 7
    LANDMARK = 8
    GRAVITY = 9


@dataclass(frozen=True)
class NodeRecord:
    """One keyframe as rtabmap stores it in Node + Data.

    Attributes:
        id: node id (from 1).
        map_id: mapping session.
        stamp_s: header stamp of the synchronised RGB image, seconds.
        T_odom_base: (4, 4) odometry pose at that stamp (Node.pose).
        image: encoded colour image (JPEG of BGR).
        depth: encoded depth (16-bit PNG or RVL).
        calibration: serialised camera model(s).
        ground_cells: compressData2 point list of ground cells in base, or None.
        obstacle_cells: compressData2 point list of obstacle cells in base, or None.
        cell_size_m: local grid cell size.
        view_point_m: (3,) where the grid was seen from, in base.
        velocity: (6,) vx vy vz vroll vpitch vyaw at the node, m/s and rad/s.
        weight: node weight (-1 intermediate).
        depth_confidence: compressData2 of the (h, w) 8UC1 depth confidence (0-100), or None; stored by 0.22+
            schemas only.
    """

    id: int
    map_id: int
    stamp_s: float
    T_odom_base: NDArrayF64
    image: bytes
    depth: bytes
    calibration: bytes
    ground_cells: bytes | None
    obstacle_cells: bytes | None
    cell_size_m: float
    view_point_m: tuple[float, float, float]
    velocity: tuple[float, float, float, float, float, float]
    weight: int = 0
    depth_confidence: bytes | None = None


def _utc(stamp_s: float) -> str:
    return datetime.datetime.fromtimestamp(stamp_s, tz=datetime.UTC).strftime("%Y-%m-%d %H:%M:%S")


class RtabmapWriter:
    """A new rtabmap database, written node by node; `close` ends it cleanly or not.

    Use as a context manager: leaving the block on an exception removes the file.
    """

    def __init__(self, path: Path, version: str) -> None:
        """Create the database with the schema release `version` writes, and Admin.version.

        Raises:
            OutputExistsError: the file exists already.
            ConvertError: `version` is not an rtabmap version.
        """
        self.path = Path(path)
        self.generation = SchemaGeneration.of(parse_version(version, "rtabmap writer"))
        refuse_existing(self.path)
        self.db = sqlite3.connect(self.path)
        self.db.executescript("PRAGMA journal_mode=MEMORY; PRAGMA synchronous=OFF;" + schema_sql(self.generation))
        self.db.execute("INSERT INTO Admin(version) VALUES (?)", (version,))

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None:
            self.db.close()
            self.path.unlink(missing_ok=True)

    def add_node(self, node: NodeRecord, *, processed_s: float) -> None:
        """Insert a node and its data; `processed_s` is when rtabmap handled it (time_enter, UTC)."""
        self.db.execute(
            "INSERT INTO Node(id, map_id, weight, stamp, pose, ground_truth_pose, velocity) VALUES (?,?,?,?,?,?,?)",
            (
                node.id,
                node.map_id,
                node.weight,
                node.stamp_s,
                encode_transform(node.T_odom_base),
                bytes(48),
                np.asarray(node.velocity, dtype="<f4").tobytes(),
            ),
        )
        values: dict[str, object] = {
            "id": node.id,
            "image": node.image,
            "depth": node.depth,
            "calibration": node.calibration,
            "ground_cells": node.ground_cells,
            "obstacle_cells": node.obstacle_cells,
            "cell_size": node.cell_size_m,
            **dict(zip(("view_point_x", "view_point_y", "view_point_z"), node.view_point_m, strict=True)),
        }
        if self.generation is not SchemaGeneration.V0_20:  # upstream binds the column from 0.22 on (NULL if none)
            values["depth_confidence"] = node.depth_confidence
        self.db.execute(
            f"INSERT INTO Data({', '.join(values)}) VALUES ({','.join('?' * len(values))})", tuple(values.values())
        )
        # The trigger stamps the wall clock; write the simulated processing time so outputs are reproducible.
        self.db.execute("UPDATE Node SET time_enter = ? WHERE id = ?", (_utc(processed_s), node.id))

    def add_link(
        self, from_id: int, to_id: int, link_type: LinkType, T_from_to: NDArrayF64, information: NDArrayF64
    ) -> None:
        """Insert a link: `T_from_to` is the pose of `to_id` in `from_id`; `information` the 6x6 inverse covariance
        (x y z roll pitch yaw)."""
        self.db.execute(
            "INSERT INTO Link(from_id, to_id, type, information_matrix, transform) VALUES (?,?,?,?,?)",
            (
                from_id,
                to_id,
                int(link_type),
                np.asarray(information, dtype="<f8").tobytes(),
                encode_transform(T_from_to),
            ),
        )

    def add_statistics(self, node_id: int, stamp_s: float, values: dict[str, float]) -> None:
        """Insert a node's statistics (`Group/Name/unit` -> value) as rtabmap's compressed string."""
        text = ";".join(f"{k}:{v:g}" for k, v in values.items()) + ";"
        self.db.execute(
            "INSERT INTO Statistics(id, stamp, data) VALUES (?,?,?)", (node_id, stamp_s, compress_string(text))
        )

    def close_clean(
        self,
        *,
        opt_ids: np.ndarray,
        T_map_base: NDArrayF64,
        grid: OccupancyGrid,
        parameters: dict[str, str],
        closed_s: float,
        memory: tuple[int, int],
    ) -> None:
        """End as a clean shutdown: optimised poses and map into Admin, an Info row with the parameters.

        A 0.23 database's Admin.dictionary_index stays NULL, as upstream leaves it unless `Kp/FlannIndexSaved`
        (default false) saves the vocabulary's FLANN index in a localisation session.

        Args:
            opt_ids: (N,) node ids of the optimised graph.
            T_map_base: (N, 4, 4) their optimised poses (map <- base).
            grid: the assembled 2D occupancy map.
            parameters: rtabmap parameters (`Group/Name` -> text value).
            closed_s: time of the close, seconds (Admin/Info time_enter).
            memory: (STM size, last signature added).
        """
        poses = np.ascontiguousarray(np.asarray(T_map_base)[:, :3, :4], dtype="<f4").reshape(1, -1)
        x0, y0 = grid.origin_xy_m
        self.db.execute(
            "UPDATE Admin SET opt_ids = ?, opt_poses = ?, opt_map = ?, opt_map_x_min = ?, opt_map_y_min = ?, "
            "opt_map_resolution = ?, time_enter = ?",
            (
                compress_data(np.asarray(opt_ids, dtype="<i4").reshape(1, -1)),
                compress_data(poses),
                compress_data(grid.data),
                x0,
                y0,
                grid.resolution_m,
                _utc(closed_s),
            ),
        )
        text = "".join(f"{k}:{v};" for k, v in sorted(parameters.items()))
        self.db.execute(
            "INSERT INTO Info(STM_size, last_sign_added, process_mem_used, database_mem_used, dictionary_size, "
            "parameters) VALUES (?,?,?,?,?,?)",
            (memory[0], memory[1], 0, self.path.stat().st_size >> 20, 0, text),
        )
        self.db.execute("UPDATE Info SET time_enter = ?", (_utc(closed_s),))
        self._finish()

    def close_unclean(self) -> None:
        """End as a killed process leaves the database: nodes and links only, no opt_* and no Info row."""
        self._finish()

    def _finish(self) -> None:
        self.db.commit()
        self.db.close()
