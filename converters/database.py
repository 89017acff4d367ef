"""What the rtabmap database alone gives: the environment cloud and map, the front keyframe images and camera.

It needs nothing from the bags, so the conversion builds it on a thread of its own beside the streaming pass,
with its own read-only connection (SQLite connections are not shared between threads).
"""

import itertools
import threading
from dataclasses import dataclass
from pathlib import Path

from realim.converters.cameras import mounted_from_calibration
from realim.converters.environment import CloudParams, OccupancyMapSource, keyframe_cloud, map_from_cloud
from realim.converters.keyframes import front_keyframes
from realim.converters.robot import database_keyframes
from realim.format.camera import MountedCamera
from realim.format.keyframes import Keyframe
from realim.format.maps import OccupancyGrid
from realim.format.sequence import PointCloud
from realim.raw.rtabmap.grid import GridParams
from realim.raw.rtabmap.reader import RtabmapDatabase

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
        warnings: the conversion's warnings (a map rasterised from the cloud).
        db_warnings: the database's, after those of reading nodes and poses (which the main connection reports).
    """

    cloud: PointCloud
    grid: OccupancyGrid
    map_from: OccupancyMapSource
    front: tuple[Keyframe, ...]
    front_camera: MountedCamera | None
    warnings: tuple[str, ...]
    db_warnings: tuple[str, ...]


def from_database(
    database: Path, params: CloudParams, rig_parameters: dict[str, str], keyframes_at_most: int, stop: threading.Event
) -> DatabaseProducts:
    """Cloud from the keyframes, map from opt_map (else from the cloud), front keyframe images and camera.

    Args:
        database: the rtabmap database (opened read-only here).
        params: cloud settings.
        rig_parameters: the rig's rtabmap parameters (`Grid/*` height limits where the database has no `Info`).
        keyframes_at_most: front keyframe images kept at most.
        stop: once set, no more keyframes are read (the result is then not used).

    Raises:
        ConvertError: the database cannot be read, has no node, or no keyframe gives a point.
    """
    with RtabmapDatabase(database) as db:
        keyframes, _ = database_keyframes(db)
        seen = len(db.warnings)
        pose = dict(zip(keyframes.ids.tolist(), keyframes.T_map_base, strict=True))
        stored = itertools.takewhile(lambda _: not stop.is_set(), db.keyframes(keyframes.ids))
        frames = ((pose[k.id], k.depth_m, k.rgb, k.calibration[0]) for k in stored)
        cloud = keyframe_cloud(frames, params)
        grid = db.optimized_map()
        warnings = []
        map_from = OccupancyMapSource.OPT_MAP
        if grid is None:
            warnings.append("no Admin.opt_map: the occupancy map is rasterised from the cloud (Grid/* height limits)")
            grid = map_from_cloud(cloud, GridParams.from_parameters(db.parameters or rig_parameters))
            map_from = OccupancyMapSource.CLOUD
        front = front_keyframes(db, keyframes, keyframes_at_most)
        models = db.first_calibration()  # the camera model only: no image decoded again
        camera = mounted_from_calibration(models[0]) if models else None
        return DatabaseProducts(cloud, grid, map_from, front, camera, tuple(warnings), tuple(db.warnings[seen:]))
