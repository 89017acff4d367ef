"""A building's environment (occupancy map and, where there is one, point cloud), its files, and shared copies.

Format v1.1: a sequence keeps its environment in its own folder (map.yaml, map.pgm, cloud.ply), or refers to
one stored once per dataset under `environments/<id>/` (with an `environment.json` manifest), so the sequences
of one building share one copy, read once per process (`ENVIRONMENTS`). docs/format.md is the specification.
"""

from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Final

from realim import __version__
from realim.errors import FormatError
from realim.format.cloud import PointCloud, read_cloud, write_cloud
from realim.format.maps import OccupancyGrid, read_map, write_map
from realim.io import read_json, sha256_file, write_json

__all__ = [
    "CLOUD_FILE",
    "ENVIRONMENTS",
    "ENVIRONMENTS_DIR",
    "ENVIRONMENT_FILE",
    "ENVIRONMENT_FORMAT",
    "ENVIRONMENT_VERSION",
    "MAP_PGM",
    "MAP_YAML",
    "Environment",
    "EnvironmentCache",
    "EnvironmentReader",
    "cloud_description",
    "environment_manifest",
    "file_records",
    "map_record",
    "write_environment",
    "write_environment_files",
]

MAP_YAML: Final = "map.yaml"
MAP_PGM: Final = "map.pgm"
CLOUD_FILE: Final = "cloud.ply"
ENVIRONMENTS_DIR: Final = "environments"
ENVIRONMENT_FILE: Final = "environment.json"
ENVIRONMENT_FORMAT: Final = "realim-environment"
ENVIRONMENT_VERSION: Final = 1


@dataclass(frozen=True)
class Environment:
    """A building's stored environment.

    Attributes:
        id: environment id, unique in its dataset (the building code, or `<building>.<k>` for a building with
            several, e.g. one per floor-plan revision).
        building: the building it belongs to.
        grid: the global occupancy map.
        cloud: the point cloud in `map`, or None for a floor plan without one.
        source: provenance, e.g. which sequences' identical copies it replaced.
    """

    id: str
    building: str
    grid: OccupancyGrid
    cloud: PointCloud | None
    source: dict[str, Any] = field(default_factory=dict)


def map_record(grid: OccupancyGrid) -> dict[str, Any]:
    """The manifest's `map` field: resolution, size in cells and extent in `map`, metres."""
    x0, x1, y0, y1 = grid.extent_m
    return {
        "resolution_m": grid.resolution_m,
        "width": grid.shape[1],
        "height": grid.shape[0],
        "extent_m": {"x_min": x0, "x_max": x1, "y_min": y0, "y_max": y1},
    }


def cloud_description(cloud: PointCloud) -> dict[str, Any]:
    """The manifest's `arrays` entry of a cloud (`cloud.ply:vertex`)."""
    p = int(cloud.points_map.shape[0])
    return {"shape": [p, 3], "dtype": "float32", "frame": "map", "unit": "m", "colors": "uint8 rgb"}


def file_records(folder: Path, names: list[str]) -> dict[str, dict[str, Any]]:
    """`{name: {sha256, bytes}}` of files in a folder, as manifests list them."""
    return {name: {"sha256": sha256_file(folder / name), "bytes": (folder / name).stat().st_size} for name in names}


def write_environment_files(grid: OccupancyGrid, cloud: PointCloud | None, folder: Path) -> list[str]:
    """Write map.yaml, map.pgm and (if any) cloud.ply into an existing folder; returns the names written."""
    write_map(grid, folder / MAP_YAML, image_name=MAP_PGM)
    if cloud is None:
        return [MAP_YAML, MAP_PGM]
    write_cloud(folder / CLOUD_FILE, cloud)
    return [MAP_YAML, MAP_PGM, CLOUD_FILE]


def write_environment(env: Environment, folder: Path) -> dict[str, Any]:
    """Write an environment's files and its environment.json into an existing empty folder.

    Returns:
        The manifest written.
    """
    names = write_environment_files(env.grid, env.cloud, folder)
    manifest = environment_manifest(
        env.id,
        env.building,
        map_spec=map_record(env.grid),
        cloud=None if env.cloud is None else cloud_description(env.cloud),
        files=file_records(folder, names),
        source=env.source,
    )
    write_json(folder / ENVIRONMENT_FILE, manifest)
    return manifest


def environment_manifest(
    env_id: str,
    building: str,
    *,
    map_spec: dict[str, Any],
    cloud: dict[str, Any] | None,
    files: dict[str, dict[str, Any]],
    source: dict[str, Any],
) -> dict[str, Any]:
    """The environment.json content (schemas/environment.schema.json).

    Args:
        env_id: environment id.
        building: its building.
        map_spec: the `map` record (`map_record`).
        cloud: the cloud's `arrays` entry (`cloud_description`), or None without a cloud.
        files: `{name: {sha256, bytes}}` of its files.
        source: provenance.
    """
    return {
        "format": ENVIRONMENT_FORMAT,
        "format_version": ENVIRONMENT_VERSION,
        "id": env_id,
        "building": building,
        "absent": [] if cloud is not None else ["cloud"],
        "map": map_spec,
        "arrays": {} if cloud is None else {f"{CLOUD_FILE}:vertex": cloud},
        "files": files,
        "source": source,
        "converter": {"name": "realim", "version": __version__},
    }


class EnvironmentReader:
    """Lazy, read-only access to a stored environment folder; the map and the cloud load on first use."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not (self.path / ENVIRONMENT_FILE).is_file():
            msg = f"{self.path}: not a realim environment (no {ENVIRONMENT_FILE}); run `realim validate` on the dataset"
            raise FormatError(msg)

    @cached_property
    def manifest(self) -> dict[str, Any]:
        """The parsed environment.json."""
        manifest = read_json(self.path / ENVIRONMENT_FILE)
        if not isinstance(manifest, dict) or manifest.get("format") != ENVIRONMENT_FORMAT:
            msg = f"{self.path / ENVIRONMENT_FILE}: field 'format' must be '{ENVIRONMENT_FORMAT}'"
            raise FormatError(msg)
        if manifest.get("format_version") != ENVIRONMENT_VERSION:
            msg = (
                f"{self.path / ENVIRONMENT_FILE}: format_version {manifest.get('format_version')!r} is not "
                f"supported by realim {__version__} (reads {ENVIRONMENT_VERSION})"
            )
            raise FormatError(msg)
        return manifest

    @property
    def id(self) -> str:
        """Environment id."""
        return str(self.manifest["id"])

    @property
    def has_cloud(self) -> bool:
        """True when the environment stores a point cloud."""
        return "cloud" not in self.manifest.get("absent", [])

    @cached_property
    def grid(self) -> OccupancyGrid:
        """The global occupancy map."""
        return read_map(self.path / MAP_YAML)

    @cached_property
    def cloud(self) -> PointCloud:
        """The point cloud.

        Raises:
            FormatError: the environment has none (a floor plan only).
        """
        if not self.has_cloud:
            msg = f"{self.path}: environment '{self.id}' has no point cloud (a map only)"
            raise FormatError(msg)
        return read_cloud(self.path / CLOUD_FILE)


class EnvironmentCache:
    """Open stored environments, so each one's map and cloud are read at most once while it is held.

    Keyed by the environment's folder and its manifest's sha256 (as the referring sequence records it), so a
    rewritten environment is read afresh; the least recently used of more than `max_entries` is dropped.
    """

    def __init__(self, max_entries: int = 8) -> None:
        self.max_entries = max_entries
        self._open: OrderedDict[tuple[str, str], EnvironmentReader] = OrderedDict()

    def open(self, folder: Path, manifest_sha256: str) -> EnvironmentReader:
        """The reader of an environment folder whose environment.json has the given sha256.

        Raises:
            FormatError: the folder is no environment, or its manifest differs from the one the sequence names.
        """
        key = (str(Path(folder).resolve()), manifest_sha256)
        if key in self._open:
            self._open.move_to_end(key)
            return self._open[key]
        reader = EnvironmentReader(folder)
        if sha256_file(reader.path / ENVIRONMENT_FILE) != manifest_sha256:
            msg = (
                f"{reader.path / ENVIRONMENT_FILE}: checksum differs from the one the sequence records "
                "(environment changed after the sequence was written); run `realim validate` on the dataset"
            )
            raise FormatError(msg)
        self._open[key] = reader
        while len(self._open) > self.max_entries:
            self._open.popitem(last=False)
        return reader

    def clear(self) -> None:
        """Forget every open environment (their arrays are freed once no one else holds them)."""
        self._open.clear()


ENVIRONMENTS: Final = EnvironmentCache()
