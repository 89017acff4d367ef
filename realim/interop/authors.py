"""The authors' preprocessed npz (Jiang et al. 2024, `datasets/dataset_gta.py`): `realim export authors` writes a
realim dataset's sequences as the files their released loader reads, `realim import authors` reads such files
back into canonical sequences.

One file holds one gap-free run of a sequence on the protocol's grid (5 Hz for `realim-v1` and `paper`), with
its T frames and every window `fidx` = 0 ... T - 30 (stride 1), so the loader's item `"{seq}.{fidx}"` indexes
`joints_a[fidx]` for `joints[fidx : fidx + 30]` (../shared/reference/protocol.md
2.1-2.3). Maps are [row = actor y, column = actor x]:

| key | shape, dtype | frame, encoding |
|---|---|---|
| `joints` | (T, 18, 3) float32 | `map`, metres |
| `joints_a` | (W, 30, 18, 3) float32 | each window's actor frame (realim's `actor_frames`), metres |
| `pose_a_mat_list` | (W, 4, 4) float64 | actor -> `map` |
| `occ_map_list` | (W, 1, 40, 40, 1) float32 | the protocol's local map: 0 free, > 0 occupied, -1 unknown |
| `traj_map_hist` | (W, 15, 40, 40, 1) float32 | history roots: Gaussian, std 2 cells, centred on (p + d) / cell |
| `traj_map_label` | (W, 15, 40, 40, 1) float32 | future roots: one-hot cell floor((p + d) / cell) |
| `scene_points`, `scene_colors` | (P, 3) float32, (P, 3) uint8 | the cloud in `map` (where the sequence has one) |
| `realim_t` | (T,) float64 | realim's addition, ignored by their loader: the frames' stamps, s since the epoch |
"""

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from tqdm import tqdm

from realim.benchmark.localmap import LocalMapper
from realim.benchmark.protocol import Protocol
from realim.benchmark.splits import by_sequence
from realim.benchmark.windows import actor_frames, load_resampled, to_actor, to_map
from realim.errors import FormatError
from realim.format.cloud import PointCloud
from realim.format.dataset import DatasetReader, dataset_writer
from realim.format.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from realim.format.sequence import HumanTrack, SequenceData, SequenceMeta, SequenceReader
from realim.format.skeleton import NUM_JOINTS, ROOT
from realim.interop.provenance import file_record, realim_name
from realim.io import atomic_dir, read_npz, write_npz
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat

__all__ = [
    "HISTORY",
    "WINDOW",
    "AuthorsRun",
    "ExportReport",
    "binary_maps",
    "export_authors",
    "gaussian_maps",
    "import_authors",
    "read_authors_file",
]

HISTORY: Final = 15  # the authors' loader slices joints_a[:, :15] as history, [15:] as future
WINDOW: Final = 30
STD_CELLS: Final = 2.0  # traj2map's Normal(0, 2) over pixel distances
REQUIRED: Final = ("joints", "joints_a", "pose_a_mat_list")
_CONSISTENT_M: Final = 1e-3  # joints_a mapped by pose_a_mat_list must give joints within this


def gaussian_maps(xy_m: NDArrayFloat, size: int, extent_m: float, std_cells: float = STD_CELLS) -> NDArrayF32:
    """The authors' history heatmaps (`traj2map`): exp(Normal(0, std).log_prob(pixel distance)) around
    (p + d) / cell (their cell corners, not realim's centres), clipped to the map.

    Args:
        xy_m: (..., 2) actor-frame positions, metres.
        size: cells per side; extent_m: the map's half-width d, metres.

    Returns:
        (..., size, size) float32, [row = actor y, column = actor x].
    """
    uv = np.clip((np.asarray(xy_m, dtype=np.float64) + extent_m) / (2.0 * extent_m / size), 0.0, size - 1.0)
    cells = np.arange(size, dtype=np.float64)
    du2 = (cells - uv[..., 0, None]) ** 2
    dv2 = (cells - uv[..., 1, None]) ** 2
    d2 = dv2[..., :, None] + du2[..., None, :]
    return (np.exp(-0.5 * d2 / std_cells**2) / (std_cells * math.sqrt(2.0 * math.pi))).astype(np.float32)


def binary_maps(xy_m: NDArrayFloat, size: int, extent_m: float) -> NDArrayF32:
    """The authors' label heatmaps: 1 on the cell floor((p + d) / cell), clipped to [0, size - 1], else 0.

    Returns:
        (..., size, size) float32, [row = actor y, column = actor x].
    """
    idx = np.clip(np.floor((np.asarray(xy_m) + extent_m) / (2.0 * extent_m / size)).astype(np.int64), 0, size - 1)
    out = np.zeros((*idx.shape[:-1], size * size), dtype=np.float32)
    np.put_along_axis(out, (idx[..., 1] * size + idx[..., 0])[..., None], 1.0, axis=-1)
    return out.reshape(*idx.shape[:-1], size, size)


@dataclass(frozen=True)
class ExportReport:
    """What `export_authors` wrote.

    Attributes:
        path: the output folder.
        files: npz files written (one per gap-free run of a sequence with at least one window).
        windows: windows over all files.
        skipped: sequences with no window (too short, or gaps everywhere).
    """

    path: Path
    files: int
    windows: int
    skipped: tuple[str, ...]


def _runs(valid: NDArrayBool, length: int) -> Iterator[slice]:
    """Maximal runs of valid frames at least `length` long."""
    edges = np.flatnonzero(np.diff(np.r_[0, valid.astype(np.int8), 0]))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if stop - start >= length:
            yield slice(int(start), int(stop))


def _run_arrays(reader: SequenceReader, protocol: Protocol, mapper: LocalMapper, joints_map: NDArrayF32) -> dict[
    str, np.ndarray
]:  # fmt: skip
    """The authors' arrays of one gap-free run (T frames, T - 29 windows) of a sequence."""
    spec = protocol.local_map
    n_windows = joints_map.shape[0] - WINDOW + 1
    windows = np.stack([joints_map[s : s + WINDOW] for s in range(n_windows)])  # (W, 30, 18, 3)
    T_map_actor = actor_frames(windows[:, :HISTORY], protocol)
    joints_a = to_actor(windows, T_map_actor)
    root_xy = joints_a[:, :, ROOT, :2]
    arrays: dict[str, np.ndarray] = {
        "joints": joints_map,
        "joints_a": joints_a,
        "pose_a_mat_list": T_map_actor,
        "occ_map_list": mapper.maps(reader, T_map_actor)[:, None, :, :, None],
        "traj_map_hist": gaussian_maps(root_xy[:, :HISTORY], spec.size, spec.extent_m)[..., None],
        "traj_map_label": binary_maps(root_xy[:, HISTORY:], spec.size, spec.extent_m)[..., None],
    }
    return arrays


def export_authors(
    dataset: DatasetReader,
    sequence_ids: Sequence[str],
    out: Path,
    protocol: Protocol,
    *,
    progress: bool = False,
) -> ExportReport:
    """Write the sequences' authors' npz files into a new folder `out` (built aside, renamed when complete).

    Args:
        dataset: the dataset.
        sequence_ids: the sequences (a set of a split).
        out: the new folder: `<seq>.npz`, or `<seq>_<k>.npz` for the k-th gap-free run of a sequence with gaps.
        protocol: gives the rate, gap rule, actor frame and local maps; its windows must be 15 + 15 frames.

    Raises:
        FormatError: the protocol's windows are not 15 + 15, or no sequence has a window.
        OutputExistsError: `out` exists.
    """
    if (protocol.history, protocol.future) != (HISTORY, WINDOW - HISTORY):
        msg = (
            f"protocol '{protocol.name}' has {protocol.history} + {protocol.future} frame windows; the authors' "
            f"loader reads {HISTORY} + {WINDOW - HISTORY} (use realim-v1 or paper)"
        )
        raise FormatError(msg)
    mapper = LocalMapper(protocol)
    files = windows = 0
    skipped: list[str] = []
    with atomic_dir(out) as tmp:
        for seq_id in tqdm(sequence_ids, desc="export authors", unit="seq", disable=not progress, dynamic_ncols=True):
            reader = dataset.sequence(seq_id)
            track = load_resampled(reader, protocol)
            runs = list(_runs(track.valid, WINDOW))
            if not runs:
                skipped.append(seq_id)
                continue
            cloud = reader.cloud if reader.has_cloud else None
            for k, run in enumerate(runs, start=1):
                arrays = _run_arrays(reader, protocol, mapper, track.joints_map[run])
                arrays["realim_t"] = track.t[run]
                if cloud is not None:
                    arrays["scene_points"] = cloud.points_map
                    arrays["scene_colors"] = cloud.colors
                name = seq_id if len(runs) == 1 else f"{seq_id}_{k}"
                write_npz(tmp / f"{name}.npz", arrays)
                files += 1
                windows += arrays["joints_a"].shape[0]
        if files == 0:
            msg = f"{dataset.path}: no sequence has a window of {WINDOW} frames under '{protocol.name}'"
            raise FormatError(msg)
    return ExportReport(path=out, files=files, windows=windows, skipped=tuple(skipped))


@dataclass(frozen=True)
class AuthorsRun:
    """One authors' npz file read back.

    Attributes:
        path: the file.
        t_s: (T,) float64 stamps, seconds (its `realim_t`, else `t0_s` + k / rate).
        joints_map: (T, 18, 3) float32 joints in the world (map) frame, metres.
        T_map_actor: (W, 4, 4) float64 actor -> world.
        occ_maps: (W, size, size) float32 local maps.
        cloud: `scene_points` / `scene_colors`, where the file has them.
    """

    path: Path
    t_s: NDArrayF64
    joints_map: NDArrayF32
    T_map_actor: NDArrayF64
    occ_maps: NDArrayF32
    cloud: PointCloud | None


def _shape_error(path: Path, key: str, shape: tuple[int, ...], expected: str) -> FormatError:
    return FormatError(f"{path}: '{key}' has shape {shape}, expected {expected}")


def read_authors_file(path: Path, *, rate_hz: float = 5.0, t0_s: float = 0.0) -> AuthorsRun:
    """Read and check one authors' npz (no pickles: the arrays the loader reads are plain).

    Raises:
        FormatError: not an npz, a required key missing, a shape that does not fit the others, a joint layout
            other than realim's 18 (GTA-IM's 21: `realim import gta-im`), or joints_a and pose_a_mat_list that do
            not give back joints.
    """
    a = read_npz(path)
    missing = [k for k in REQUIRED if k not in a]
    if missing:
        msg = f"{path}: no '{missing[0]}' array; an authors' npz holds {', '.join(REQUIRED)}, occ_map_list, ..."
        raise FormatError(msg)
    joints = np.asarray(a["joints"], dtype=np.float32)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.shape[0] < WINDOW:
        raise _shape_error(path, "joints", joints.shape, f"(T >= {WINDOW}, {NUM_JOINTS}, 3) (realim's 18 joints)")
    n_windows = joints.shape[0] - WINDOW + 1
    joints_a, T_map_actor = a["joints_a"], np.asarray(a["pose_a_mat_list"], dtype=np.float64)
    if joints_a.shape[0] < n_windows or joints_a.shape[1:] != (WINDOW, NUM_JOINTS, 3):
        raise _shape_error(path, "joints_a", joints_a.shape, f"({n_windows}, {WINDOW}, {NUM_JOINTS}, 3)")
    if T_map_actor.shape != (joints_a.shape[0], 4, 4):
        raise _shape_error(path, "pose_a_mat_list", T_map_actor.shape, f"({joints_a.shape[0]}, 4, 4)")
    windows = np.stack([joints[s : s + WINDOW] for s in range(n_windows)])
    err = np.abs(to_map(joints_a[:n_windows], T_map_actor[:n_windows]) - windows)
    if np.nanmax(err, initial=0.0) > _CONSISTENT_M:
        w = int(np.nanargmax(np.nanmax(err, axis=(1, 2, 3))))
        msg = f"{path}: window {w}: joints_a mapped by pose_a_mat_list is {np.nanmax(err) * 1e3:.1f} mm off joints"
        raise FormatError(msg)
    occ = a.get("occ_map_list")
    if occ is None or occ.ndim != 5 or occ.shape[0] != joints_a.shape[0] or occ.shape[1] != 1 or occ.shape[4] != 1:
        shape = None if occ is None else occ.shape
        raise _shape_error(path, "occ_map_list", shape or (), f"({joints_a.shape[0]}, 1, size, size, 1)")
    t = a["realim_t"].astype(np.float64) if "realim_t" in a else t0_s + np.arange(joints.shape[0]) / rate_hz
    if t.shape != (joints.shape[0],) or not np.all(np.diff(t) > 0):
        raise _shape_error(path, "realim_t", t.shape, f"({joints.shape[0]},) strictly increasing stamps")
    cloud = None
    if "scene_points" in a:
        points = np.asarray(a["scene_points"], dtype=np.float32)
        colors = a.get("scene_colors", np.full(points.shape, 128, dtype=np.uint8))
        if points.ndim != 2 or points.shape[1] != 3 or colors.shape != points.shape:
            raise _shape_error(path, "scene_points/scene_colors", points.shape, "(P, 3) each")
        cloud = PointCloud(points_map=points, colors=np.asarray(colors, dtype=np.uint8))
    return AuthorsRun(
        path=path, t_s=t, joints_map=joints, T_map_actor=T_map_actor, occ_maps=occ[:, 0, :, :, 0], cloud=cloud
    )


def mosaic_grid(runs: Sequence[AuthorsRun], extent_m: float) -> OccupancyGrid:
    """The global map as the authors' local maps saw it: every window's cells placed in the world at their
    centres; a cell any window saw occupied is occupied, else free where one saw it free, else unknown.

    Args:
        runs: the files (their windows and local maps).
        extent_m: the local maps' half-width d, metres (4.0 Real-IM, 2.5 GTA-IM).
    """
    size = runs[0].occ_maps.shape[-1]
    cell = 2.0 * extent_m / size
    c = -extent_m + (np.arange(size) + 0.5) * cell
    xy_actor = np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)  # [row = y, col = x] order
    pts = [np.einsum("wij,pj->wpi", r.T_map_actor[:, :2, :2], xy_actor) + r.T_map_actor[:, None, :2, 3] for r in runs]
    vals = [r.occ_maps.reshape(r.occ_maps.shape[0], -1) for r in runs]
    xy, v = np.concatenate([p.reshape(-1, 2) for p in pts]), np.concatenate([x.ravel() for x in vals])
    origin = np.floor(xy.min(0) / cell) * cell - cell
    rc = np.floor((xy - origin) / cell).astype(np.int64)[:, ::-1]
    h, w = rc.max(0) + 2
    flat = rc[:, 0] * w + rc[:, 1]
    occupied = np.bincount(flat[v > 0], minlength=h * w) > 0
    free = np.bincount(flat[v == 0], minlength=h * w) > 0
    data = np.where(occupied, OCCUPIED, np.where(free, FREE, UNKNOWN)).astype(np.int8).reshape(h, w)
    return OccupancyGrid(data=data, resolution_m=cell, origin_xy_m=(float(origin[0]), float(origin[1])))


def _sequence(
    run: AuthorsRun, seq_id: str, building: str, provenance: dict[str, object], grid: OccupancyGrid
) -> SequenceData:
    """The canonical sequence of one file: joints finite in some frame are present, NaN (confidence 0) elsewhere.

    Raises:
        FormatError: the root is not finite in every frame.
    """
    finite: NDArrayBool = np.asarray(np.isfinite(run.joints_map).all(axis=-1))
    present = tuple(int(j) for j in np.flatnonzero(finite.any(axis=0)))
    if not np.isfinite(run.joints_map[:, ROOT]).all():
        msg = f"{run.path}: the root (joint {ROOT}) is not finite in every frame"
        raise FormatError(msg)
    joints = np.where(finite[..., None], run.joints_map, np.nan).astype(np.float32)
    meta = SequenceMeta(
        id=seq_id,
        building=building,
        actor="unknown",
        rig="authors-npz",
        joints_present=present,
        source={
            **provenance,
            "files": [file_record(run.path)],
        },
        report={
            "dropped_frames": {},
            "track_coverage": 1.0,
            "warnings": [],
            "import": {"kind": "authors", "source_frames": int(run.t_s.size)},
        },
        description=f"imported from the authors' npz {run.path.name}",
    )
    human = HumanTrack(
        t=run.t_s,
        joints_map=joints,
        conf=np.asarray(finite, dtype=np.float32),
        interpolated=np.zeros(run.t_s.size, bool),
    )
    return SequenceData(meta=meta, human=human, robot=None, grid=grid, cloud=run.cloud)


def import_authors(
    files: Sequence[Path],
    out: Path,
    *,
    extent_m: float = 4.0,
    rate_hz: float = 5.0,
    building: str = "authors",
    licence: str = "unknown",
    progress: bool = False,
) -> Path:
    """Import authors' npz files into a new dataset: one sequence per file (id = its stem), joints in the world
    frame, the cloud from `scene_points`, the map a mosaic of the files' local maps (one per import, shared).

    Every file is read and checked before anything is written.

    Raises:
        FormatError: a malformed file (see `read_authors_file`).
        OutputExistsError: `out` exists.
    """
    runs = [read_authors_file(p, rate_hz=rate_hz) for p in tqdm(files, desc="read", disable=not progress)]
    grid = mosaic_grid(runs, extent_m)
    ids = [realim_name(r.path.stem) for r in runs]
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        msg = f"two files make sequence id '{twice[0]}' (one file name in two folders?); rename one"
        raise FormatError(msg)
    provenance = {"kind": "authors-npz", "licence": licence, "extent_m": extent_m, "rate_hz": rate_hz}
    with dataset_writer(out, name=realim_name(building), source=provenance, share_environments=True) as builder:
        for seq_id, run in zip(ids, runs, strict=True):
            builder.add(_sequence(run, seq_id, realim_name(building), provenance, grid))
        builder.add_split(by_sequence(ids))
    return out
