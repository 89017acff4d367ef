"""Path-only trajectory files with an optional map -> a realim dataset (`realim import tracks`).

ETH/UCY-style pedestrian files (`frame ped x y`, whitespace, 2.5 Hz), lab and mall tracking exports (CSV with
a header) arrive as rows of (time, track id, x, y[, z][, heading]). Each track becomes one robot-less,
path-only format v1.1 sequence (`joints_present` [17]: the root alone), split where the track has a gap longer
than `max_gap_s`; every sequence of one import shares the building's map (a shared environment). The map is a
ROS map_server YAML, or an image with its resolution, origin and free colour; without one, an all-unknown map
covering the tracks.

The format has no field for a per-frame facing, so a `heading` column (yaw about +z in `map`, radians) is kept
the way realim keeps facing for skeletons: in the hips. The left and right hip are written `HIP_HALF_WIDTH_M`
either side of the root across the heading (`joints_present` [11, 12, 17]), so the protocols' hip fallback for
windows that stand still (`realim.benchmark.windows.actor_yaw`: left hip minus right hip, turned -90 deg)
recovers the heading.
"""

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Final

import numpy as np
from tqdm import tqdm

from realim.benchmark.splits import by_sequence
from realim.errors import FormatError
from realim.format.dataset import dataset_writer
from realim.format.maps import FREE, FREE_THRESH, OCCUPIED, OCCUPIED_THRESH, UNKNOWN, OccupancyGrid, read_map, read_pgm
from realim.format.sequence import HumanTrack, SequenceData, SequenceMeta
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint
from realim.interop.provenance import file_record, realim_name
from realim.typing import NDArrayF32, NDArrayF64

__all__ = [
    "FreeColour",
    "ImageMap",
    "ImportReport",
    "Role",
    "TrackOptions",
    "TrackTable",
    "import_tracks",
    "parse_columns",
    "read_track_file",
    "split_tracks",
]

_NO_MAP_MARGIN_M: Final = 2.0  # the all-unknown map reaches this far beyond the tracks
_NO_MAP_RESOLUTION_M: Final = 0.1
GAP_STEPS: Final = 3.0  # without --max-gap: a step longer than this many median steps splits a track
HIP_HALF_WIDTH_M: Final = 0.1  # a heading is kept as hips this far either side of the root
HEADING_LIMIT_RAD: Final = 2.0 * math.pi  # headings in [-pi, pi] and [0, 2 pi] are both accepted
HEADING_JOINTS: Final = (int(Joint.LEFT_HIP), int(Joint.RIGHT_HIP), ROOT)  # joints_present with a heading


@unique
class Role(StrEnum):
    """What a column of a track file holds (`--columns`)."""

    TIME = "t"  # time, in units of `time_scale_s` seconds (frame numbers with a scale of 1 / fps)
    TRACK = "id"  # track (person) id
    X = "x"
    Y = "y"
    Z = "z"  # root height; without it, `root_height_m`
    HEADING = "heading"  # facing, yaw about +z in `map`, radians; kept as the hips (see the module docstring)
    SKIP = "-"  # a column the importer ignores


@unique
class FreeColour(StrEnum):
    """Which end of a map image's grey scale is free space."""

    WHITE = "white"  # map_server's default (negate 0): white free, black occupied
    BLACK = "black"  # negate 1


def parse_columns(spec: str) -> tuple[Role, ...]:
    """Column roles from `--columns`, e.g. "t,id,x,y" (ETH/UCY), "id,-,t,x,y,z" or "t,id,x,y,heading".

    Raises:
        FormatError: an unknown role, a role twice, or t, id, x or y missing.
    """
    names = [s.strip() for s in spec.split(",")]
    valid = ", ".join(r.value for r in Role)
    try:
        roles = tuple(Role(n) for n in names)
    except ValueError as err:
        msg = f"--columns '{spec}': each column is one of {valid} ({err})"
        raise FormatError(msg) from err
    named = [r for r in roles if r is not Role.SKIP]
    missing = [r.value for r in (Role.TIME, Role.TRACK, Role.X, Role.Y) if r not in roles]
    if missing or len(set(named)) != len(named):
        msg = f"--columns '{spec}': needs t, id, x and y once each (missing {', '.join(missing) or 'none'})"
        raise FormatError(msg)
    return roles


@dataclass(frozen=True)
class TrackOptions:
    """How to read track files.

    Attributes:
        columns: the role of each column, by position.
        delimiter: "," for CSV; None for whitespace (chosen from the suffix when `None` and the file is .csv).
        header_lines: lines to skip at the top of each file (a CSV's header row).
        time_scale_s: seconds per unit of the time column (ETH/UCY frame numbers: 0.04 at 25 fps).
        time_offset_s: added to every time, seconds (the Unix time of time 0, where known).
        length_scale_m: metres per unit of x, y, z (0.01 for centimetres, 0.001 for millimetres).
        root_height_m: root (hip centre) height above the floor where the file has no z, metres.
        max_gap_s: a track is split where consecutive rows are further apart, seconds; None: GAP_STEPS times
            the file's median step.
        min_frames: shorter pieces are dropped (and counted in the report).
    """

    columns: tuple[Role, ...] = (Role.TIME, Role.TRACK, Role.X, Role.Y)
    delimiter: str | None = None
    header_lines: int = 0
    time_scale_s: float = 1.0
    time_offset_s: float = 0.0
    length_scale_m: float = 1.0
    root_height_m: float = 0.9
    max_gap_s: float | None = None
    min_frames: int = 2


@dataclass(frozen=True)
class ImageMap:
    """A floor-plan image as the map: its geometry and colours.

    Attributes:
        image: PGM (read by realim) or PNG/JPEG (read by OpenCV, the convert extra), grey or colour.
        resolution_m: metres per pixel.
        origin_xy_m: map-frame position of the image's lower-left corner, metres.
        free: which colour is free space; map_server's thresholds decide occupied, free and unknown.
    """

    image: Path
    resolution_m: float
    origin_xy_m: tuple[float, float]
    free: FreeColour = FreeColour.WHITE


@dataclass(frozen=True)
class TrackTable:
    """The rows of one track file, in file order.

    Attributes:
        path: the file.
        t_s: (R,) float64 seconds.
        track: (R,) track ids as text.
        xyz_m: (R, 3) float64 root positions in the map frame, metres.
        heading_rad: (R,) float64 facing, yaw about +z in `map`, radians; None without a heading column.
    """

    path: Path
    t_s: NDArrayF64
    track: tuple[str, ...]
    xyz_m: NDArrayF64
    heading_rad: NDArrayF64 | None = None


@dataclass(frozen=True)
class TrackPiece:
    """One gap-free piece of one track: what becomes a sequence.

    Attributes:
        track: the track id.
        t_s: (N,) strictly increasing seconds.
        xyz_m: (N, 3) root positions, metres.
        heading_rad: (N,) facing, yaw about +z in `map`, radians; None without a heading column.
    """

    track: str
    t_s: NDArrayF64
    xyz_m: NDArrayF64
    heading_rad: NDArrayF64 | None = None


@dataclass(frozen=True)
class ImportReport:
    """What an import made.

    Attributes:
        path: the dataset written.
        sequences: sequences written.
        tracks: distinct tracks read.
        dropped_pieces: pieces shorter than `min_frames`, left out.
        frames: frames written, over all sequences.
    """

    path: Path
    sequences: int
    tracks: int
    dropped_pieces: int
    frames: int


def _track_id(text: str) -> str:
    """A track id as text: "3.0" (how ETH/UCY files write integers) becomes "3"."""
    try:
        value = float(text)
    except ValueError:
        return text
    return str(int(value)) if value.is_integer() else text


def read_track_file(path: Path, options: TrackOptions) -> TrackTable:
    """Read one track file's rows.

    Raises:
        FormatError: a row with the wrong number of columns, a value that is not a finite number or a heading
            outside +-HEADING_LIMIT_RAD (the line is named), or no rows.
    """
    delimiter = options.delimiter if options.delimiter is not None else ("," if path.suffix == ".csv" else None)
    roles = options.columns
    width = len(roles)
    col = {role: roles.index(role) for role in roles if role is not Role.SKIP}
    numeric = [r for r in (Role.TIME, Role.X, Role.Y, Role.Z, Role.HEADING) if r in col]
    values: list[list[float]] = []
    tracks: list[str] = []
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    for number, line in enumerate(lines[options.header_lines :], start=options.header_lines + 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in (line.split(delimiter) if delimiter else line.split())]
        if len(cells) != width:
            msg = f"{path}:{number}: {len(cells)} columns, but --columns names {width}; fix --columns or the file"
            raise FormatError(msg)
        try:
            row = [float(cells[col[r]]) for r in numeric]
        except ValueError as err:
            msg = f"{path}:{number}: not a number ({err}); skip a header row with --header-lines 1"
            raise FormatError(msg) from err
        if not all(math.isfinite(v) for v in row):
            msg = f"{path}:{number}: a time, coordinate or heading is not finite"
            raise FormatError(msg)
        if Role.HEADING in col and abs(yaw_rad := row[numeric.index(Role.HEADING)]) > HEADING_LIMIT_RAD:
            msg = f"{path}:{number}: heading {yaw_rad:g} is not an angle in radians (|heading| <= 2 pi); degrees?"
            raise FormatError(msg)
        values.append(row)
        tracks.append(_track_id(cells[col[Role.TRACK]]))
    if not values:
        msg = f"{path}: no rows (after {options.header_lines} header line(s))"
        raise FormatError(msg)
    arr = np.asarray(values, dtype=np.float64)
    z = arr[:, numeric.index(Role.Z)] * options.length_scale_m if Role.Z in col else options.root_height_m
    xyz = np.empty((arr.shape[0], 3))
    xyz[:, 0] = arr[:, numeric.index(Role.X)] * options.length_scale_m
    xyz[:, 1] = arr[:, numeric.index(Role.Y)] * options.length_scale_m
    xyz[:, 2] = z
    t = arr[:, numeric.index(Role.TIME)] * options.time_scale_s + options.time_offset_s
    heading = arr[:, numeric.index(Role.HEADING)] if Role.HEADING in col else None
    return TrackTable(path=path, t_s=t, track=tuple(tracks), xyz_m=xyz, heading_rad=heading)


def split_tracks(table: TrackTable, max_gap_s: float | None) -> list[TrackPiece]:
    """Group rows by track, sort by time and split at gaps.

    Args:
        table: the file's rows.
        max_gap_s: split where consecutive rows of a track are further apart; None: GAP_STEPS times the
            median step over all tracks of the file.

    Raises:
        FormatError: a track has two rows at the same time.
    """
    ids = np.asarray(table.track)
    by_track: dict[str, np.ndarray] = {}
    for tid in dict.fromkeys(table.track):  # first-seen order
        rows = np.flatnonzero(ids == tid)
        by_track[tid] = rows[np.argsort(table.t_s[rows], kind="stable")]
    steps = np.concatenate([np.diff(table.t_s[rows]) for rows in by_track.values()])
    if np.any(steps <= 0):
        tid = next(t for t, rows in by_track.items() if np.any(np.diff(table.t_s[rows]) <= 0))
        msg = f"{table.path}: track '{tid}' has two rows at the same time; each track needs one row per time"
        raise FormatError(msg)
    gap_s = max_gap_s if max_gap_s is not None else (GAP_STEPS * float(np.median(steps)) if steps.size else 0.0)
    pieces: list[TrackPiece] = []
    for tid, rows in by_track.items():
        cuts = np.flatnonzero(np.diff(table.t_s[rows]) > gap_s + 1e-9) + 1
        for part in np.split(rows, cuts):
            heading = None if table.heading_rad is None else table.heading_rad[part]
            pieces.append(TrackPiece(track=tid, t_s=table.t_s[part], xyz_m=table.xyz_m[part], heading_rad=heading))
    return pieces


def image_grid(spec: ImageMap) -> OccupancyGrid:
    """A floor-plan image as a grid, by map_server's threshold rule.

    Raises:
        FormatError: the image is missing or unreadable, or its geometry is not positive and finite.
    """
    if not (spec.resolution_m > 0 and math.isfinite(spec.resolution_m)):
        msg = f"{spec.image}: map resolution must be a positive number of metres per pixel, got {spec.resolution_m}"
        raise FormatError(msg)
    if spec.image.suffix.lower() == ".pgm":
        pixels = read_pgm(spec.image)
    else:
        import cv2  # the convert extra: PNG and JPEG floor plans

        image = cv2.imread(str(spec.image), cv2.IMREAD_GRAYSCALE)
        if image is None:
            msg = f"{spec.image}: not an image OpenCV can read (PNG, JPEG, PGM)"
            raise FormatError(msg)
        pixels = np.asarray(image, dtype=np.uint8)
    level = pixels.astype(np.float64) / 255.0
    p_occupied = 1.0 - level if spec.free is FreeColour.WHITE else level
    data = np.where(p_occupied > OCCUPIED_THRESH, OCCUPIED, np.where(p_occupied < FREE_THRESH, FREE, UNKNOWN))
    return OccupancyGrid(
        data=np.ascontiguousarray(np.flipud(data).astype(np.int8)),  # image top row = largest y
        resolution_m=spec.resolution_m,
        origin_xy_m=spec.origin_xy_m,
    )


def unknown_grid(xy_m: NDArrayF64) -> OccupancyGrid:
    """An all-unknown map covering positions with a margin: the map is never optional, but no map is known."""
    lo = np.floor((xy_m.min(0) - _NO_MAP_MARGIN_M) / _NO_MAP_RESOLUTION_M) * _NO_MAP_RESOLUTION_M
    hi = xy_m.max(0) + _NO_MAP_MARGIN_M
    w, h = (np.ceil((hi - lo) / _NO_MAP_RESOLUTION_M)).astype(int)
    return OccupancyGrid(
        data=np.full((int(h), int(w)), UNKNOWN, dtype=np.int8),
        resolution_m=_NO_MAP_RESOLUTION_M,
        origin_xy_m=(float(lo[0]), float(lo[1])),
    )


def _human(piece: TrackPiece) -> HumanTrack:
    """A path-only track: the root, with a heading also the hips across it; every other joint NaN, confidence 0."""
    n = piece.t_s.size
    joints: NDArrayF32 = np.full((n, NUM_JOINTS, 3), np.nan, dtype=np.float32)
    joints[:, ROOT] = piece.xyz_m
    conf: NDArrayF32 = np.zeros((n, NUM_JOINTS), dtype=np.float32)
    if piece.heading_rad is not None:
        # facing (cos h, sin h); the person's left is that turned +90 deg: (-sin h, cos h), level with the root
        left = np.stack([-np.sin(piece.heading_rad), np.cos(piece.heading_rad), np.zeros(n)], axis=-1)
        joints[:, Joint.LEFT_HIP] = piece.xyz_m + HIP_HALF_WIDTH_M * left
        joints[:, Joint.RIGHT_HIP] = piece.xyz_m - HIP_HALF_WIDTH_M * left
    conf[:, _joints_present(piece)] = 1.0
    return HumanTrack(t=piece.t_s.copy(), joints_map=joints, conf=conf, interpolated=np.zeros(n, dtype=bool))


def _joints_present(piece: TrackPiece) -> tuple[int, ...]:
    """The joints a piece's sequence carries: the root, and the hips where the file has a heading."""
    return (ROOT,) if piece.heading_rad is None else HEADING_JOINTS


def _piece_ids(kept: Sequence[tuple[TrackTable, TrackPiece]]) -> list[str]:
    """Sequence ids `<file stem>_<track>`, with `_<k>` for the k-th piece of a track split at gaps.

    Raises:
        FormatError: two pieces get one id (files with one stem, or track ids equal once made names).
    """
    count = Counter((table.path, piece.track) for table, piece in kept)
    seen: Counter[tuple[Path, str]] = Counter()
    ids: list[str] = []
    for table, piece in kept:
        key = (table.path, piece.track)
        seen[key] += 1
        ids.append(realim_name(f"{table.path.stem}_{piece.track}" + (f"_{seen[key]}" if count[key] > 1 else "")))
    twice = [i for i, n in Counter(ids).items() if n > 1]
    if twice:
        msg = f"two tracks make sequence id '{twice[0]}' (files with one name, or such track ids); rename a file"
        raise FormatError(msg)
    return ids


def import_tracks(
    files: Sequence[Path],
    out: Path,
    options: TrackOptions,
    *,
    map_yaml: Path | None = None,
    map_image: ImageMap | None = None,
    building: str | None = None,
    licence: str = "unknown",
    name: str | None = None,
    progress: bool = False,
) -> ImportReport:
    """Import track files into a new dataset at `out`: one path-only sequence per gap-free piece of a track,
    all sharing one environment (the map), with a seeded by-sequence split `default`.

    Every file is read and checked before anything is written; the dataset is built aside and renamed into
    place, so a refusal leaves nothing at `out`.

    Args:
        files: the track files; sequence ids are `<file stem>_<track>[_<piece>]`.
        out: the new dataset folder.
        options: how to read the files.
        map_yaml: a ROS map_server YAML (with its image) as the map.
        map_image: a floor-plan image as the map (exclusive with map_yaml).
        building: the building code (default: the first file's stem).
        licence: the source's licence, recorded in each manifest's and the dataset's `source`.
        name: the dataset's name (default: the building).
        progress: show a tqdm bar over the tracks.

    Raises:
        FormatError: a malformed file or map, both maps given, or no piece long enough.
        OutputExistsError: `out` exists.
    """
    if map_yaml is not None and map_image is not None:
        msg = "give one map: --map (a map_server YAML) or --map-image, not both"
        raise FormatError(msg)
    tables = [read_track_file(p, options) for p in files]
    pieces_of = [split_tracks(t, options.max_gap_s) for t in tables]
    building = realim_name(building or files[0].stem)
    if map_yaml is not None:
        grid, map_file = read_map(map_yaml), map_yaml
    elif map_image is not None:
        grid, map_file = image_grid(map_image), map_image.image
    else:
        grid, map_file = unknown_grid(np.concatenate([t.xyz_m[:, :2] for t in tables])), None
    inputs = [*files, *([map_file] if map_file is not None else [])]
    source_files = [file_record(p) for p in inputs]
    kept = [(t, p) for t, ps in zip(tables, pieces_of, strict=True) for p in ps if p.t_s.size >= options.min_frames]
    dropped = sum(len(ps) for ps in pieces_of) - len(kept)
    if not kept:
        msg = f"{files[0]}: no track has {options.min_frames} or more frames between gaps; lower --min-frames"
        raise FormatError(msg)
    provenance = {"kind": "tracks", "files": source_files, "licence": licence, "options": _options_json(options)}
    ids = _piece_ids(kept)
    with dataset_writer(
        out, name=realim_name(name or building), description=f"path-only tracks imported from {len(files)} file(s)",
        source=provenance, share_environments=True,
    ) as builder:  # fmt: skip
        pairs = zip(ids, kept, strict=True)
        for seq_id, (table, piece) in tqdm(pairs, total=len(ids), desc="import tracks", unit="track",
                                           disable=not progress, dynamic_ncols=True):  # fmt: skip
            meta = SequenceMeta(
                id=seq_id,
                building=building,
                actor=realim_name(f"{table.path.stem}.{piece.track}"),
                rig="tracks",
                joints_present=_joints_present(piece),
                source=provenance,
                report={
                    "dropped_frames": {},
                    "track_coverage": 1.0,
                    "warnings": [],
                    "import": {"kind": "tracks", "source_frames": int(piece.t_s.size)},
                },
                description=f"track {piece.track} of {table.path.name}",
            )
            builder.add(SequenceData(meta=meta, human=_human(piece), robot=None, grid=grid, cloud=None))
        builder.add_split(by_sequence(ids))
    return ImportReport(
        path=out,
        sequences=len(ids),
        tracks=len({(t.path, p.track) for t, ps in zip(tables, pieces_of, strict=True) for p in ps}),
        dropped_pieces=dropped,
        frames=sum(p.t_s.size for _, p in kept),
    )


def _options_json(options: TrackOptions) -> dict[str, object]:
    """The reading options as recorded in the provenance (so the import can be repeated)."""
    return {
        "columns": ",".join(r.value for r in options.columns),
        "delimiter": options.delimiter,
        "header_lines": options.header_lines,
        "time_scale_s": options.time_scale_s,
        "time_offset_s": options.time_offset_s,
        "length_scale_m": options.length_scale_m,
        "root_height_m": options.root_height_m,
        "max_gap_s": options.max_gap_s,
        "min_frames": options.min_frames,
    }
