"""Benchmark protocols as data: rate, window lengths, actor frame, local map, horizons (docs/protocol.md)."""

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from realim.errors import FormatError, ProtocolError
from realim.io import read_shipped_or_file, shipped_names
from realim.schema import first_schema_error


@dataclass(frozen=True)
class Horizon:
    """A reported error: the mean over a set of future frames (0-based; frame k is (k+1)/rate seconds ahead)."""

    label: str
    frames: tuple[int, ...]


@dataclass(frozen=True)
class LocalMapSpec:
    """The local occupancy map around the actor.

    Attributes:
        size: cells per side.
        extent_m: half-width of the square, metres (the map covers [-extent, extent] in actor x and y).
        source: "cloud" (occupied-voxel counts from the point cloud) or "grid" (the global 2D map).
        values: "counts" (occupied voxels per column) or "binary".
        z_band_m: (low, high) band around the root height whose points count, metres.
        exclude_below_z_m: map-frame height under which points are floor, metres.
        voxel_m: height of the voxels stacked in each cell's column, metres (their width is the cell's).
        unknown_value: the value of unknown cells.
    """

    size: int
    extent_m: float
    source: str
    values: str
    z_band_m: tuple[float, float]
    exclude_below_z_m: float
    voxel_m: float
    unknown_value: float

    @property
    def cell_m(self) -> float:
        """Edge of one map cell, metres."""
        return 2.0 * self.extent_m / self.size


@dataclass(frozen=True)
class HeadingSpec:
    """How the actor frame's x axis is chosen: the root displacement between two history frames (negative
    indices from the end), falling back to the hips' facing when the displacement is shorter than a minimum."""

    from_frame: int
    to_frame: int
    min_displacement_m: float
    fallback: str


@dataclass(frozen=True)
class Protocol:
    """A benchmark protocol, loaded from a protocol file and checked against schemas/protocol.schema.json."""

    name: str
    description: str
    rate_hz: float
    history: int
    future: int
    stride: int
    max_interpolated_s: float
    heading: HeadingSpec
    local_map: LocalMapSpec
    horizons: tuple[Horizon, ...]
    means: tuple[Horizon, ...]
    path_dims: int
    errors: tuple[str, ...]
    sha256: str

    @property
    def window(self) -> int:
        """Frames per window, history plus future."""
        return self.history + self.future

    @property
    def labels(self) -> tuple[str, ...]:
        """Labels of every reported horizon and mean, in order."""
        return tuple(h.label for h in (*self.horizons, *self.means))


def _frames_of(spec: dict[str, Any], rate_hz: float, future: int, where: str) -> tuple[int, ...]:
    """Resolve a horizon spec to 0-based future frame indices.

    `seconds`: the frame at exactly that time ahead, or the two neighbours when it falls between frames.
    `up_to_seconds`: every frame up to and including that time. `frames`: explicit indices.
    """
    if "frames" in spec:
        frames = tuple(int(f) for f in spec["frames"])
    elif "seconds" in spec:
        pos = spec["seconds"] * rate_hz - 1.0
        lo, hi = math.floor(pos + 1e-9), math.ceil(pos - 1e-9)
        frames = (lo,) if lo >= hi else (lo, hi)
    else:
        last = math.floor(spec["up_to_seconds"] * rate_hz - 1.0 + 1e-9)
        frames = tuple(range(last + 1))
    if not frames or min(frames) < 0 or max(frames) >= future:
        msg = f"{where}: horizon '{spec['label']}' needs future frames {list(frames)}, protocol has 0..{future - 1}"
        raise ProtocolError(msg)
    return frames


def protocol_from_json(doc: Any, where: str = "protocol") -> Protocol:
    """Build a protocol from a parsed protocol document.

    Raises:
        ProtocolError: the document breaks the schema or names frames outside the window.
    """
    if error := first_schema_error(doc, "protocol"):
        msg = f"{where}: {error}"
        raise ProtocolError(msg)
    rate, future, history = float(doc["rate_hz"]), int(doc["future"]), int(doc["history"])
    h = doc["actor_frame"]["heading"]
    for key in ("from_frame", "to_frame"):
        if -h[key] > history:
            msg = f"{where}: actor_frame.heading.{key} {h[key]} reaches before the {history}-frame history"
            raise ProtocolError(msg)
    lm = doc["local_map"]
    band = lm.get("z_band_m", [-1.0, 0.5])
    canonical = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
    return Protocol(
        name=doc["name"],
        description=doc.get("description", ""),
        rate_hz=rate,
        history=history,
        future=future,
        stride=int(doc["stride"]),
        max_interpolated_s=float(doc["gaps"]["max_interpolated_s"]),
        heading=HeadingSpec(
            from_frame=int(h["from_frame"]),
            to_frame=int(h["to_frame"]),
            min_displacement_m=float(h.get("min_displacement_m", 0.0)),
            fallback=h.get("fallback", "hips"),
        ),
        local_map=LocalMapSpec(
            size=int(lm["size"]),
            extent_m=float(lm["extent_m"]),
            source=lm["source"],
            values=lm.get("values", "counts"),
            z_band_m=(float(band[0]), float(band[1])),
            exclude_below_z_m=float(lm.get("exclude_below_z_m", 0.2)),
            voxel_m=float(lm.get("voxel_m", 0.2)),
            unknown_value=float(lm.get("unknown_value", -1)),
        ),
        horizons=tuple(Horizon(s["label"], _frames_of(s, rate, future, where)) for s in doc["horizons"]),
        means=tuple(Horizon(s["label"], _frames_of(s, rate, future, where)) for s in doc["means"]),
        path_dims=int(doc["path_dims"]),
        errors=tuple(doc["errors"]),
        sha256=hashlib.sha256(canonical).hexdigest(),
    )


def builtin_protocols() -> list[str]:
    """Names of the protocols shipped with realim."""
    return shipped_names("realim.benchmark.protocols")


def load_protocol(name_or_path: str | Path) -> Protocol:
    """A shipped protocol by name ("realim-v1", "paper") or a protocol file by path.

    Raises:
        ProtocolError: unknown name, or the file is not a valid protocol.
    """
    try:
        doc, where = read_shipped_or_file(name_or_path, "realim.benchmark.protocols", "protocol")
    except FormatError as err:
        raise ProtocolError(str(err)) from err
    return protocol_from_json(doc, where=where)
