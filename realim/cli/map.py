"""`realim map`: the environment alone from an rtabmap database, without bags.

The point cloud from the keyframes' depth and calibration at their optimised poses (odometry poses where the
database has none), and the occupancy map from rtabmap's `Admin.opt_map`, else its keyframes' local grids, else
rasterised from the cloud (`--map-fallback` forces either): the converters' own environment code
(converters/database.py), so a map made here equals the one `realim convert` gives the recording.
"""

import dataclasses
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import click

from realim.cli.options import existing_path, map_fallback_option, new_path

if TYPE_CHECKING:
    from realim.converters.database import DatabaseProducts
    from realim.converters.environment import CloudParams, MapFallback, OccupancyMapSource

__all__ = ["CLOUD_FILE", "COMMANDS", "MAP_FILE", "REPORT_FILE", "MapReport", "PoseSource", "write_environment"]

CLOUD_FILE: Final = "cloud.ply"
MAP_FILE: Final = "map.yaml"  # map_server YAML; map.pgm beside it
REPORT_FILE: Final = "report.json"
_POSITIVE: Final = click.FloatRange(0.0, min_open=True)
_ODOMETRY_WARNING: Final = (
    "no Admin.opt_poses (rtabmap did not shut down cleanly): keyframes are placed at their odometry poses "
    "(Node.pose), which drift"
)


@unique
class PoseSource(StrEnum):
    """Which poses placed the keyframes."""

    OPTIMISED = "optimised"  # Admin.opt_poses (rtabmap's graph after optimisation; a clean shutdown writes it)
    ODOMETRY = "odometry"  # Node.pose (the graph's odometry poses; they drift)


@dataclass(frozen=True)
class MapReport:
    """What `realim map` used and made (report.json).

    Attributes:
        database: the database file.
        rtabmap_version: its Admin.version.
        schema: the column set it was read as: 0.20.0 (0.17 to 0.21), 0.22.0, 0.23.0 (0.23 and newer).
        depth_format: how keyframe depth is stored ("png", "rvl"), None without depth.
        nodes: Node rows.
        poses: which poses placed the keyframes.
        keyframes: keyframes whose depth went into the cloud.
        cloud_points: points in cloud.ply (5 cm voxels).
        map_from: where the occupancy map came from.
        map_cells: (rows, cols) of the map.
        map_resolution_m: its cell size, metres.
        warnings: what was assumed or skipped, in order.
    """

    database: str
    rtabmap_version: str
    schema: str
    depth_format: str | None
    nodes: int
    poses: PoseSource
    keyframes: int
    cloud_points: int
    map_from: "OccupancyMapSource"
    map_cells: tuple[int, int]
    map_resolution_m: float
    warnings: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """The JSON document."""
        doc = dataclasses.asdict(self)
        return {**doc, "poses": self.poses.value, "map_from": self.map_from.value, "map_cells": list(self.map_cells)}


def _report(database: Path, products: "DatabaseProducts") -> MapReport:
    """The report of an environment built from `database`."""
    from realim.raw.rtabmap.reader import RtabmapDatabase
    from realim.raw.rtabmap.schema import SchemaGeneration

    odometry = () if products.optimised else (_ODOMETRY_WARNING,)
    with RtabmapDatabase(database) as db:  # its header only: the products hold what was read
        version, schema, depth, nodes = (
            db.version_text,
            SchemaGeneration.of(db.version),
            db.depth_format(),
            db.count("Node"),
        )
    return MapReport(
        database=str(database),
        rtabmap_version=version,
        schema=schema.value,
        depth_format=depth,
        nodes=nodes,
        poses=PoseSource.OPTIMISED if products.optimised else PoseSource.ODOMETRY,
        keyframes=products.keyframes,
        cloud_points=int(products.cloud.points_map.shape[0]),
        map_from=products.map_from,
        map_cells=products.grid.shape,
        map_resolution_m=float(products.grid.resolution_m),
        warnings=(*products.pose_warnings, *odometry, *products.db_warnings, *products.warnings),
    )


def write_environment(
    database: Path,
    out: Path,
    params: "CloudParams",
    rig_parameters: dict[str, str],
    *,
    map_fallback: "MapFallback | None" = None,
    min_confidence: int = 0,
) -> MapReport:
    """Build the environment of an rtabmap database into a new folder `out` (cloud.ply, map.yaml + map.pgm,
    report.json), written aside and renamed into place.

    Args:
        database: the rtabmap database (read-only).
        out: the folder to create.
        params: cloud settings.
        rig_parameters: rtabmap parameters to assume where the database has no `Info` row (`Grid/*` limits).
        map_fallback: without opt_map, where the map comes from (None: `MapFallback.AUTO`, as the converter).
        min_confidence: depth pixels of lower Data.depth_confidence (0-100) are left out (0: all).

    Raises:
        ConvertError: not a readable rtabmap database, one lacking a table or column it needs, no usable depth,
            or, without opt_map, no local grid where they are forced.
        OutputExistsError: `out` exists.
    """
    import threading

    from realim.converters.database import from_database
    from realim.converters.environment import MapFallback
    from realim.format.maps import write_map
    from realim.format.sequence import write_cloud
    from realim.io import atomic_dir, refuse_existing, write_json

    refuse_existing(out)
    fallback = MapFallback.AUTO if map_fallback is None else map_fallback
    products = from_database(
        database, params, rig_parameters, 0, threading.Event(), map_fallback=fallback, min_confidence=min_confidence
    )
    report = _report(database, products)
    with atomic_dir(out) as tmp:
        write_cloud(tmp / CLOUD_FILE, products.cloud)
        write_map(products.grid, tmp / MAP_FILE)
        write_json(tmp / REPORT_FILE, report.to_json())
    return report


@click.command("map")
@click.argument("database", type=existing_path)
@click.option("-o", "--out", type=new_path, required=True, help="Folder to create (cloud.ply, map.yaml/.pgm, report).")
@click.option("--rig", default="jiang2024", show_default=True, help="Rig whose Grid/* limits apply without Info.")
@click.option(
    "--decimation",
    type=click.IntRange(1),
    help="Use every n-th depth pixel [default: the converter's, 4 as rtabmap-export].",
)
@click.option("--max-depth-m", type=_POSITIVE, help="Farthest depth used, metres [default: the converter's, 4 m].")
@click.option("--voxel-m", type=_POSITIVE, help="Voxel edge of the cloud, metres [default: the converter's, 5 cm].")
@click.option(
    "--min-confidence",
    default=0,
    show_default=True,
    type=click.IntRange(0, 100),
    help="Leave out depth pixels below this Data.depth_confidence (0-100; rtabmap 0.22+ databases).",
)
@map_fallback_option
def map_command(
    database: Path,
    out: Path,
    rig: str,
    decimation: int | None,
    max_depth_m: float | None,
    voxel_m: float | None,
    min_confidence: int,
    map_fallback: str,
) -> None:
    """Write the environment of an rtabmap database to OUT: cloud, occupancy map, report.

    The cloud is back-projected from the keyframes' depth at rtabmap's optimised poses (odometry poses after an
    unclean shutdown); the map is rtabmap's opt_map, else assembled from the keyframes' local grids, else
    rasterised from the cloud (--map-fallback forces either). report.json says which. No bags needed; the
    database is opened read-only.

    \b
    Example:
        realim map recording/ha_f1_seq1.db -o ha_f1_env
    """
    from realim.converters.environment import CloudParams, MapFallback
    from realim.raw.rig import load_rig

    default = CloudParams()
    params = dataclasses.replace(
        default,
        decimation=default.decimation if decimation is None else decimation,
        max_depth_m=default.max_depth_m if max_depth_m is None else max_depth_m,
        voxel_m=default.voxel_m if voxel_m is None else voxel_m,
    )
    report = write_environment(
        database,
        out,
        params,
        load_rig(rig).rtabmap_parameters,
        map_fallback=MapFallback(map_fallback),
        min_confidence=min_confidence,
    )
    click.echo(
        f"wrote {out}: {report.cloud_points} points from {report.keyframes} keyframes ({report.poses} poses), "
        f"map from {report.map_from}"
    )
    for warning in report.warnings:
        click.echo(f"warning: {warning}", err=True)


COMMANDS = (map_command,)
