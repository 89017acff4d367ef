"""What the rtabmap database alone gives: the environment cloud and map, the front keyframe images and camera.

It needs nothing from the bags, so the conversion builds it on a thread of its own beside the streaming pass,
with its own read-only connection (SQLite connections are not shared between threads); `realim map` builds the
environment from it alone.
"""

import itertools
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realim.converters.cameras import mounted_from_calibration
from realim.converters.environment import (
    CloudParams,
    MapFallback,
    OccupancyMapSource,
    keyframe_cloud,
    map_from_cloud,
)
from realim.converters.keyframes import front_keyframes
from realim.converters.poses import KeyframePoses
from realim.converters.robot import database_keyframes
from realim.errors import ConvertError
from realim.format.camera import MountedCamera
from realim.format.keyframes import Keyframe
from realim.format.maps import OccupancyGrid
from realim.format.sequence import PointCloud
from realim.raw.rtabmap.codecs import Calibration
from realim.raw.rtabmap.grid import GridParams, local_grid_in_map, map_from_local_grids
from realim.raw.rtabmap.reader import Keyframe as StoredKeyframe
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.typing import NDArrayF32, NDArrayF64, NDArrayU8

__all__ = ["DatabaseProducts", "from_database"]


@dataclass(frozen=True)
class DatabaseProducts:
    """What the database gave.

    Attributes:
        cloud: the environment cloud in `map`.
        grid: the occupancy map.
        map_from: where the map came from.
        front: the front keyframe images, in time order.
        front_camera: the front camera from the first stored calibration, None if there is none usable.
        warnings: the conversion's warnings (a map assembled from local grids or rasterised from the cloud).
        db_warnings: the database's, after those of reading nodes and poses (which the main connection reports).
        pose_warnings: the database's warnings up to reading nodes and poses (opening it included).
        optimised: the keyframes were placed at rtabmap's optimised poses (False: odometry, Node.pose).
        keyframes: keyframes whose depth went into the cloud.
    """

    cloud: PointCloud
    grid: OccupancyGrid
    map_from: OccupancyMapSource
    front: tuple[Keyframe, ...]
    front_camera: MountedCamera | None
    warnings: tuple[str, ...]
    db_warnings: tuple[str, ...]
    pose_warnings: tuple[str, ...]
    optimised: bool
    keyframes: int


def _confident_depth(frame: StoredKeyframe, min_confidence: int) -> NDArrayF32:
    """The keyframe's depth with pixels below the confidence threshold invalid (as rtabmap's cloudFromDepth)."""
    if min_confidence <= 0 or frame.depth_confidence is None:
        return frame.depth_m
    return np.where(frame.depth_confidence >= min_confidence, frame.depth_m, np.float32(0.0))


def _local_grid_map(db: RtabmapDatabase, keyframes: KeyframePoses) -> OccupancyGrid | None:
    """rtabmap's map assembled from the keyframes' local grids at their poses, or None if none has one."""
    pose = dict(zip(keyframes.ids.tolist(), keyframes.T_map_base, strict=True))
    grids = list(db.local_grids(keyframes.ids))
    if not grids:
        return None
    cells = [local_grid_in_map(pose[g.id], g.ground_base, g.obstacle_base, g.empty_base) for g in grids]
    return map_from_local_grids(cells, grids[0].cell_m)


def _fallback_map(
    db: RtabmapDatabase, keyframes: KeyframePoses, cloud: PointCloud, fallback: MapFallback, rig: dict[str, str]
) -> tuple[OccupancyGrid, OccupancyMapSource, str]:
    """The map of a database without Admin.opt_map, where it came from, and the warning saying so.

    Raises:
        ConvertError: local grids forced but no keyframe has one.
    """
    if fallback is not MapFallback.CLOUD and (grid := _local_grid_map(db, keyframes)) is not None:
        return (
            grid,
            OccupancyMapSource.LOCAL_GRIDS,
            "no Admin.opt_map: the occupancy map is assembled from the keyframes' local grids",
        )
    if fallback is MapFallback.LOCAL_GRIDS:
        msg = (
            f"{db.path}: no Admin.opt_map and no keyframe has a local grid (Data.ground_cells / obstacle_cells); "
            "use --map-fallback cloud or auto"
        )
        raise ConvertError(msg)
    why = "(--map-fallback cloud)" if fallback is MapFallback.CLOUD else "and no keyframe has a local grid:"
    warning = f"no Admin.opt_map {why} the occupancy map is rasterised from the cloud (Grid/* height limits)"
    return map_from_cloud(cloud, GridParams.from_parameters(db.parameters or rig)), OccupancyMapSource.CLOUD, warning


def _no_cloud_message(db: RtabmapDatabase, keyframes: KeyframePoses, err: ConvertError) -> str:
    """Why a database gave no cloud, naming the database, and saying when it holds no map either."""
    if db.optimized_map() is not None or next(db.local_grids(keyframes.ids), None) is not None:
        return f"{db.path}: {err}"
    return (
        f"{db.path}: no keyframe depth gave a point, and there is no Admin.opt_map and no local grid: neither a cloud "
        "nor a map to make; record with rtabmap keeping its sensor data (Mem/BinDataKept true, not localisation mode)"
    )


def from_database(
    database: Path,
    params: CloudParams,
    rig_parameters: dict[str, str],
    keyframes_at_most: int,
    stop: threading.Event,
    *,
    map_fallback: MapFallback = MapFallback.AUTO,
    min_confidence: int = 0,
) -> DatabaseProducts:
    """Cloud from the keyframes, map from opt_map (else `map_fallback`), front images, camera.

    Args:
        database: the rtabmap database (opened read-only here).
        params: cloud settings.
        rig_parameters: the rig's rtabmap parameters (`Grid/*` height limits where the database has no `Info`).
        keyframes_at_most: front keyframe images kept at most.
        stop: once set, no more keyframes are read (the result is then not used).
        map_fallback: without opt_map, where the map comes from: the keyframes' local grids at their poses
            where any has one, else the cloud (auto), or forced.
        min_confidence: depth pixels whose Data.depth_confidence (0-100) is below this are left out of the
            cloud (rtabmap-export's confidence threshold; 0: all).

    Raises:
        ConvertError: the database cannot be read, has no node, no keyframe gives a point, or, without opt_map,
            no local grid where they are forced.
    """
    with RtabmapDatabase(database) as db:
        keyframes, optimised = database_keyframes(db)
        seen = len(db.warnings)
        pose = dict(zip(keyframes.ids.tolist(), keyframes.T_map_base, strict=True))
        used: list[int] = []

        def frames() -> Iterator[tuple[NDArrayF64, NDArrayF32, NDArrayU8 | None, Calibration]]:
            for k in itertools.takewhile(lambda _: not stop.is_set(), db.keyframes(keyframes.ids)):
                used.append(k.id)
                yield pose[k.id], _confident_depth(k, min_confidence), k.rgb, k.calibration[0]

        try:
            cloud = keyframe_cloud(frames(), params)
        except ConvertError as err:
            raise ConvertError(_no_cloud_message(db, keyframes, err)) from err
        grid, map_from, warnings = db.optimized_map(), OccupancyMapSource.OPT_MAP, []
        if grid is None:
            grid, map_from, warning = _fallback_map(db, keyframes, cloud, map_fallback, rig_parameters)
            warnings.append(warning)
        front = front_keyframes(db, keyframes, keyframes_at_most)
        models = db.first_calibration()  # the camera model only: no image decoded again
        camera = mounted_from_calibration(models[0]) if models else None
        if models and camera is None:
            warnings.append(
                f"the front camera model ({models[0].width} x {models[0].height}, {models[0].D.size} distortion "
                "coefficients) is not one a sequence records (plumb_bob or none): the sequence has no front camera"
            )
        return DatabaseProducts(
            cloud,
            grid,
            map_from,
            front,
            camera,
            tuple(warnings),
            tuple(db.warnings[seen:]),
            tuple(db.warnings[:seen]),
            optimised,
            len(used),
        )
