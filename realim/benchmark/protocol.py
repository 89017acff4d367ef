"""Benchmark protocols as data: rate, window lengths, actor frame, local map, horizons (docs/protocol.md)."""

import hashlib
import json
import math
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Any

from realim.errors import FormatError, ProtocolError
from realim.io import read_shipped_or_file, shipped_names
from realim.schema import first_schema_error

__all__ = [
    "HeadingFallback",
    "HeadingSpec",
    "HiddenSpec",
    "Horizon",
    "LocalMapSpec",
    "MapSource",
    "MapValues",
    "Protocol",
    "builtin_protocols",
    "load_protocol",
    "protocol_from_json",
]


@dataclass(frozen=True)
class Horizon:
    """A reported error: the mean over a set of future frames (0-based; frame k is (k+1)/rate seconds ahead)."""

    label: str
    frames: tuple[int, ...]


@unique
class MapSource(StrEnum):
    """Where a local map's occupancy comes from."""

    CLOUD = "cloud"  # occupied-voxel counts from the point cloud
    GRID = "grid"  # the global 2D occupancy map


@unique
class MapValues(StrEnum):
    """What a local map's cells hold."""

    COUNTS = "counts"  # occupied voxels in the cell's column
    BINARY = "binary"  # 1 where any voxel is occupied


@unique
class HeadingFallback(StrEnum):
    """The actor frame's x axis when the root moved less than the minimum displacement."""

    HIPS = "hips"  # the facing of the hip line
    NONE = "none"  # keep the (short) displacement


@dataclass(frozen=True)
class LocalMapSpec:
    """The local occupancy map around the actor.

    Attributes:
        size: cells per side.
        extent_m: half-width of the square, metres (the map covers [-extent, extent] in actor x and y).
        source: where occupancy comes from.
        values: what the cells hold.
        z_band_m: (low, high) band around the root height whose points count, metres.
        exclude_below_z_m: map-frame height under which points are floor, metres.
        voxel_m: height of the voxels stacked in each cell's column, metres (their width is the cell's).
        unknown_value: the value of unknown cells.
    """

    size: int
    extent_m: float
    source: MapSource
    values: MapValues
    z_band_m: tuple[float, float]
    exclude_below_z_m: float
    voxel_m: float
    unknown_value: float

    def __post_init__(self) -> None:
        # records read back from checkpoints and JSON carry the plain strings
        object.__setattr__(self, "source", MapSource(self.source))
        object.__setattr__(self, "values", MapValues(self.values))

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
    fallback: HeadingFallback

    def __post_init__(self) -> None:
        object.__setattr__(self, "fallback", HeadingFallback(self.fallback))


@dataclass(frozen=True)
class HiddenSpec:
    """Which windows a hidden-test phase scores and serves (protocol field `hidden`; docs/protocol.md).

    A hidden phase keeps a window only if the first source sample its history depends on comes more than
    `guard_s` after the last source sample of every earlier kept window's future (of the same actor), so no
    served history holds, or brackets closely, a scored future (realim.benchmark.hidden).

    Attributes:
        guard_s: least time between a scored future's last source sample and the next served history's first,
            seconds.
    """

    guard_s: float


@dataclass(frozen=True)
class Protocol:
    """A benchmark protocol, loaded from a protocol file and checked against schemas/protocol.schema.json.

    `hidden` is None when the file defines no hidden-phase rule (such a protocol cannot run a hidden phase).
    `sha256` hashes the document less its `hidden` rule, which picks windows but changes no window's meaning.
    """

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
    hidden: HiddenSpec | None = None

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
    # the hash names what windows, model inputs and scores of a window mean; the hidden-phase rule only picks
    # which windows a hidden phase uses, so checkpoints and prediction files keep their hash when it is added
    scored = {key: value for key, value in doc.items() if key != "hidden"}
    canonical = json.dumps(scored, sort_keys=True, separators=(",", ":")).encode()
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
            fallback=HeadingFallback(h.get("fallback", "hips")),
        ),
        local_map=LocalMapSpec(
            size=int(lm["size"]),
            extent_m=float(lm["extent_m"]),
            source=MapSource(lm["source"]),
            values=MapValues(lm.get("values", "counts")),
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
        hidden=HiddenSpec(guard_s=float(doc["hidden"]["guard_s"])) if "hidden" in doc else None,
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
