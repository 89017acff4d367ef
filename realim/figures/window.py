"""`realim plot window`: protocol windows over their occupancy map, as the paper's Fig. 1b draws them.

Each panel shows one window: the local map the model sees (actor frame: x along the heading, y to the left, the
present root at the origin) or, with an extent, a crop of the sequence's global map (`map` frame); the observed
history in green, the true future in blue, each prediction file's forecast in its red shade; the robot at the
last history frame, with the field of view of its person-facing (rear) camera. An optional 3D panel beside each
map shows the skeletons at chosen horizons. Several windows make a grid, one row of panels per window.

Format v1.1 sequences may lack the cloud or the robot (imported path-only data: `realim import tracks`, ETH/UCY).
Without a cloud, a protocol whose local maps come from the cloud gets its local map drawn from the sequence's
occupancy map instead (as a `grid` protocol builds it; the panel's title says so); without a robot, no robot or
camera is drawn.
"""

from collections import Counter
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Final, cast

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d import Axes3D

from realim.benchmark.localmap import local_maps_from_cloud, local_maps_from_grid, obstacle_points
from realim.benchmark.metrics import horizon_errors, path_errors, pose_errors
from realim.benchmark.prediction import Prediction, read_prediction
from realim.benchmark.protocol import LocalMapSpec, MapSource, MapValues, Protocol
from realim.benchmark.score import MM, Truth, load_truth
from realim.benchmark.windows import actor_frames
from realim.figures.style import (
    CAMERA,
    HISTORY,
    MARKERS,
    ROBOT,
    TRUTH,
    FigureError,
    Width,
    figure_style,
    method_color,
    new_figure,
)
from realim.format.camera import MountedCamera
from realim.format.dataset import DatasetReader
from realim.format.maps import OccupancyGrid
from realim.format.sequence import SequenceReader
from realim.format.skeleton import DRAW_BONES, ROOT
from realim.geometry import interpolate_poses, invert, transform_points
from realim.palette import occupancy_shades
from realim.typing import NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayInt, NDArrayU8

__all__ = ["CONE_RANGE_M", "Forecast", "RankBy", "WindowView", "load_windows", "window_figure"]

CONE_RANGE_M: Final = 3.0  # how far the camera's view cone is drawn
_LEGEND_IN: Final = 0.45  # height kept for the legend under the panels


@unique
class RankBy(StrEnum):
    """Which error picks the worst windows."""

    PATH = "path"
    POSE = "pose"


@dataclass(frozen=True)
class Forecast:
    """One prediction file's forecast of a window.

    Attributes:
        label: the method (with the file name where two files share one).
        joints_map: (F, 18, 3) float32 forecast in `map`, metres (NaN limbs for path-only files).
    """

    label: str
    joints_map: NDArrayF32


@dataclass(frozen=True)
class WindowView:
    """Everything one window's panels draw.

    Attributes:
        window_id: "<sequence>.<start frame>".
        title: the panel title (the id; with --worst also the ranking error, on a second line).
        T_map_actor: (4, 4) actor frame -> `map`.
        history_map: (H, 18, 3) observed history in `map`, metres.
        truth_map: (F, 18, 3) true future in `map`, metres.
        forecasts: each prediction file's forecast, in the order the files were given.
        local_map: (size, size) the protocol's local map (row = actor y, column = actor x).
        local_map_from: what `local_map` was built from: the protocol's source, or the grid for a sequence
            without a cloud.
        grid: the sequence's global occupancy map.
        T_map_base: (4, 4) the robot's base at the last history frame, or None when its track does not cover it.
        camera: the robot's rear (person-facing) camera, or None when the sequence records none.
    """

    window_id: str
    title: str
    T_map_actor: NDArrayF64
    history_map: NDArrayF32
    truth_map: NDArrayF32
    forecasts: tuple[Forecast, ...]
    local_map: NDArrayF32
    local_map_from: MapSource
    grid: OccupancyGrid
    T_map_base: NDArrayF64 | None
    camera: MountedCamera | None


def _labels(preds: list[Prediction], paths: list[Path]) -> list[str]:
    """Methods as legend labels, made unique with the file name where two files share a method."""
    methods = [str(p.metadata["method"]) for p in preds]
    counts = Counter(methods)
    return [m if counts[m] == 1 else f"{m} ({p.name})" for m, p in zip(methods, paths, strict=True)]


def _read_predictions(
    dataset: DatasetReader, paths: list[Path], truth: Truth, *, split: str, set_name: str, protocol: Protocol
) -> list[Prediction]:
    """Prediction files through the validator `realim score` uses, and made for this very dataset.

    Raises:
        SubmissionError: a file fails validation against the set's windows.
        FigureError: a file's metadata names another dataset (or another version of it).
    """
    ids = truth.index.window_ids()
    preds = [read_prediction(p, protocol=protocol, expected_ids=ids, split=split, set_name=set_name) for p in paths]
    want = {"name": dataset.name, "version": str(dataset.manifest.get("version", ""))}
    for path, pred in zip(paths, preds, strict=True):
        made_for = pred.metadata.get("dataset") or {}
        if made_for.get("name") != want["name"] or made_for.get("version") != want["version"]:
            msg = (f"{path}: made for dataset '{made_for.get('name')}' {made_for.get('version')}, plotting "
                   f"'{want['name']}' {want['version']}; predict again for this dataset")  # fmt: skip
            raise FigureError(msg)
    return preds


def _window_errors_mm(pred: Prediction, truth: Truth, protocol: Protocol, by: RankBy) -> tuple[NDArrayF64, str]:
    """(W,) each window's error at the protocol's last reported horizon (mean over 3 s in realim-v1), mm."""
    horizons = (*protocol.horizons, *protocol.means)
    if by is RankBy.PATH:
        per_frame = path_errors(pred.joints, truth.future, protocol.path_dims)
    elif pred.path_only:
        msg = f"method '{pred.metadata['method']}' forecasts paths only; rank its windows with --by path"
        raise FigureError(msg)
    else:
        per_frame = pose_errors(pred.joints, truth.future)
    return horizon_errors(per_frame, horizons)[:, -1] * MM, horizons[-1].label


def _worst_apart(truth: Truth, errors_mm: NDArrayF64, count: int) -> list[int]:
    """The `count` windows with the largest errors that share no frame with a worse one.

    Stride-1 windows overlap by all but one frame, so the plain top N is one situation N times over; taking the
    worst first and then only windows of other sequences, or at least a window length apart, shows N situations.
    """
    window = truth.index.protocol.window
    _, start = truth.index.locate(np.arange(errors_mm.size))
    order = np.argsort(np.where(np.isfinite(errors_mm), -errors_mm, np.inf), kind="stable")
    picked: list[int] = []
    for i in order[np.isfinite(errors_mm[order])]:
        seq = truth.seq_of_window[i]
        if all(truth.seq_of_window[j] != seq or abs(int(start[j]) - int(start[i])) >= window for j in picked):
            picked.append(int(i))
            if len(picked) == count:
                break
    return picked


def _pick(
    truth: Truth, preds: list[Prediction], protocol: Protocol, window_ids: tuple[str, ...], worst: int | None,
    by: RankBy, where: str,
) -> tuple[NDArrayInt, list[str]]:  # fmt: skip
    """Indices of the windows to draw and their titles: the ids asked for, then the `worst` of the first file."""
    ids = truth.index.window_ids()
    position = {str(w): i for i, w in enumerate(ids)}
    chosen, titles = [], []
    for wid in window_ids:
        if wid not in position:
            example = f"e.g. '{ids[0]}'" if ids.size else "it has none"
            msg = f"window '{wid}' is not in {where} ({ids.size} windows, {example}); ids are <sequence>.<start frame>"
            raise FigureError(msg)
        chosen.append(position[wid])
        titles.append(wid)
    if worst is not None:
        if not preds:
            msg = "--worst ranks the windows of a prediction file; give one with -p"
            raise FigureError(msg)
        errors_mm, label = _window_errors_mm(preds[0], truth, protocol, by)
        for i in _worst_apart(truth, errors_mm, worst):
            chosen.append(i)
            titles.append(f"{ids[i]}\n{preds[0].metadata['method']} {by} error {label}: {errors_mm[i]:.0f} mm")
    if not chosen:
        msg = "no window chosen: give --window ID (repeatable) or --worst N with a prediction file"
        raise FigureError(msg)
    return np.array(chosen, dtype=np.int64), titles


def _local_maps(
    dataset: DatasetReader, truth: Truth, windows: NDArrayInt, T_map_actor: NDArrayF64
) -> tuple[NDArrayF32, list[MapSource]]:
    """The local map of each chosen window, built as the model inputs build it, and what it was built from.

    A sequence without a cloud (format v1.1 `absent`) has its local maps built from its occupancy map, as a
    protocol with `local_map.source` grid builds them, whatever the protocol's source.

    Returns:
        (N, size, size) float32 maps (row = actor y, column = actor x) and each window's source.
    """
    spec = truth.index.protocol.local_map
    out = np.empty((windows.size, spec.size, spec.size), dtype=np.float32)
    sources = [spec.source] * windows.size
    seq = truth.seq_of_window[windows]
    for s in np.unique(seq):
        sel = np.flatnonzero(seq == s)
        reader = dataset.sequence(truth.index.sequence_ids[s])
        if spec.source is MapSource.CLOUD and reader.has_cloud:
            out[sel] = local_maps_from_cloud(obstacle_points(reader.cloud, spec), spec, T_map_actor[sel])
        else:
            out[sel] = local_maps_from_grid(reader.grid, spec, T_map_actor[sel])
            for i in sel:
                sources[i] = MapSource.GRID
    return out, sources


def load_windows(
    dataset: DatasetReader,
    predictions: list[Path],
    *,
    split: str,
    set_name: str,
    protocol: Protocol,
    window_ids: tuple[str, ...] = (),
    worst: int | None = None,
    by: RankBy = RankBy.PATH,
) -> tuple[WindowView, ...]:
    """The windows to draw: those named, then the `worst` of the first prediction file that do not overlap.

    Raises:
        FigureError: an unknown window id, nothing chosen, a file for another dataset, or pose ranking of a
            path-only file.
        SubmissionError: a prediction file fails validation against the set's windows.
        FormatError, ProtocolError: the split or set does not exist.
    """
    truth = load_truth(dataset, split, set_name, protocol)
    preds = _read_predictions(dataset, predictions, truth, split=split, set_name=set_name, protocol=protocol)
    where = f"split '{split}' set '{set_name}' under {protocol.name}"
    windows, titles = _pick(truth, preds, protocol, window_ids, worst, by, where)
    history, future = truth.history[windows], truth.future[windows]
    T_map_actor = actor_frames(history, protocol)
    local, local_from = _local_maps(dataset, truth, windows, T_map_actor)
    labels = _labels(preds, predictions)
    seq, start = truth.index.locate(windows)
    ids = truth.index.window_ids()
    views = []
    for n, w in enumerate(windows):
        reader = dataset.sequence(truth.index.sequence_ids[seq[n]])
        t_present = float(truth.index.tracks[seq[n]].t[start[n] + protocol.history - 1])
        T_map_base = _robot_at(reader, t_present)
        views.append(WindowView(
            window_id=str(ids[w]),
            title=titles[n],
            T_map_actor=T_map_actor[n],
            history_map=history[n],
            truth_map=future[n],
            forecasts=tuple(Forecast(lab, p.joints[w]) for lab, p in zip(labels, preds, strict=True)),
            local_map=local[n],
            local_map_from=local_from[n],
            grid=reader.grid,
            T_map_base=T_map_base,
            camera=reader.meta.cameras.get("rear"),
        ))  # fmt: skip
    return tuple(views)


def _robot_at(reader: SequenceReader, t_s: float) -> NDArrayF64 | None:
    """(4, 4) `T_map_base` of the robot at `t_s`, or None without a robot track or outside it."""
    if not reader.has_robot:
        return None
    robot = reader.robot
    if not (robot.t.size > 1 and robot.t[0] <= t_s <= robot.t[-1]):
        return None
    return interpolate_poses(np.array([t_s]), robot.t, robot.T_map_base)[0]


def _local_map_shades(local: NDArrayFloat, spec: LocalMapSpec, source: MapSource) -> NDArrayU8:
    """Grey levels of a local map in the viewer's shading: more occupied voxels in a cell, darker."""
    lo, hi = spec.z_band_m
    levels = 1.0
    if source is MapSource.CLOUD and spec.values is MapValues.COUNTS:
        levels = max(1.0, float(np.ceil((hi - lo) / spec.voxel_m - 1e-9)))
    percent = np.where(local < 0, -1.0, np.clip(local / levels, 0.0, 1.0) * 100.0)
    return occupancy_shades(np.round(percent).astype(np.int8))


def _draw_map(ax: Axes, view: WindowView, spec: LocalMapSpec, extent_m: float | None) -> NDArrayF64:
    """The panel's map; returns T_draw_map, the (4, 4) transform from `map` into the panel's frame."""
    if extent_m is None:
        e = spec.extent_m
        shades = _local_map_shades(view.local_map, spec, view.local_map_from)
        ax.imshow(shades, cmap="gray", vmin=0, vmax=255, origin="lower", extent=(-e, e, -e, e), zorder=0)
        ax.set_xlim(-e, e)
        ax.set_ylim(-e, e)
        ax.set_xlabel("actor x (m)")
        ax.set_ylabel("actor y (m)")
        return invert(view.T_map_actor)
    grid = view.grid
    cx, cy = view.T_map_actor[:2, 3]
    rc = grid.cell_of(np.array([[cx - extent_m, cy - extent_m], [cx + extent_m, cy + extent_m]]))
    h, w = grid.shape
    r0, c0 = np.clip(rc[0], 0, [h, w])
    r1, c1 = np.clip(rc[1] + 1, 0, [h, w])
    if r1 > r0 and c1 > c0:
        x0, y0 = grid.cell_centers(np.array([r0, c0])) - grid.resolution_m / 2
        x1, y1 = grid.cell_centers(np.array([r1 - 1, c1 - 1])) + grid.resolution_m / 2
        ax.imshow(occupancy_shades(grid.data[r0:r1, c0:c1]), cmap="gray", vmin=0, vmax=255, origin="lower",
                  extent=(x0, x1, y0, y1), zorder=0)  # fmt: skip
    ax.set_xlim(cx - extent_m, cx + extent_m)
    ax.set_ylim(cy - extent_m, cy + extent_m)
    ax.set_xlabel("map x (m)")
    ax.set_ylabel("map y (m)")
    return np.eye(4)


def _xy(T_draw_map: NDArrayF64, joints_map: NDArrayFloat) -> NDArrayF64:
    """(T, 2) the root of each frame in the panel's frame."""
    return transform_points(T_draw_map, joints_map[:, ROOT].astype(np.float64))[:, :2]


def _draw_robot(ax: Axes, view: WindowView, T_draw_map: NDArrayF64) -> None:
    """The robot's base as an arrowhead along its heading, and its rear camera's horizontal field of view."""
    if view.T_map_base is None:
        return
    T_draw_base = T_draw_map @ view.T_map_base
    x, y = T_draw_base[:2, 3]
    yaw = float(np.degrees(np.arctan2(T_draw_base[1, 0], T_draw_base[0, 0])))
    if view.camera is not None:
        T = T_draw_base @ view.camera.T_base_optical
        forward = T[:2, 2] / max(float(np.linalg.norm(T[:2, 2])), 1e-9)
        half = float(np.arctan2(view.camera.camera.width / 2.0, view.camera.camera.fx))
        rays = [np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ forward for a in (-half, half)]
        cone = np.array([T[:2, 3], T[:2, 3] + CONE_RANGE_M * rays[0], T[:2, 3] + CONE_RANGE_M * rays[1]])
        ax.add_patch(Polygon(cone, closed=True, facecolor=(*CAMERA, 0.18), edgecolor=CAMERA, linewidth=0.5,
                             zorder=1))  # fmt: skip
    ax.plot([x], [y], linestyle="none", marker=(3, 0, round(yaw - 90.0)), markersize=6, color=ROBOT,
            markeredgecolor="white", markeredgewidth=0.5, zorder=8)  # fmt: skip


def _draw_paths(ax: Axes, view: WindowView, T_draw_map: NDArrayF64) -> None:
    """History (green), truth (blue) and forecasts (red shades); the future lines start at the present root."""
    history = _xy(T_draw_map, view.history_map)
    present = history[-1:]
    ax.plot(*history.T, color=HISTORY, marker="o", markersize=1.8, zorder=5)
    ax.plot(*np.concatenate([present, _xy(T_draw_map, view.truth_map)]).T, color=TRUTH, marker="o",
            markersize=1.8, zorder=5)  # fmt: skip
    for k, f in enumerate(view.forecasts):
        ax.plot(*np.concatenate([present, _xy(T_draw_map, f.joints_map)]).T, color=method_color(k),
                marker=MARKERS[k % len(MARKERS)], markersize=1.8, zorder=6)  # fmt: skip
    ax.plot(*present.T, linestyle="none", marker="o", markersize=3.5, color=HISTORY, markeredgecolor="white",
            markeredgewidth=0.5, zorder=7)  # fmt: skip


def _horizon_frames(protocol: Protocol, pose_s: tuple[float, ...]) -> list[int]:
    """0-based future frames nearest each requested horizon (frame k lies (k + 1) / rate seconds ahead).

    Raises:
        FigureError: a horizon beyond the forecast (or before its first frame).
    """
    first_s, last_s = 1.0 / protocol.rate_hz, protocol.future / protocol.rate_hz
    for s in pose_s:
        if not first_s / 2.0 <= s <= last_s + first_s / 2.0:
            msg = f"--pose {s:g}: {protocol.name} forecasts {first_s:g} s to {last_s:g} s ahead; pick a horizon in it"
            raise FigureError(msg)
    return sorted({int(np.clip(round(s * protocol.rate_hz) - 1, 0, protocol.future - 1)) for s in pose_s})


def _bones(ax: Axes3D, joints_actor: NDArrayFloat, color: tuple[float, float, float], alpha: float = 1.0) -> None:
    """One skeleton's drawing bones in 3D; bones with a missing end are left out."""
    for a, b in DRAW_BONES:
        seg = joints_actor[[a, b]]
        if np.isfinite(seg).all():
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=color, linewidth=0.8, alpha=alpha)
    ax.plot(*joints_actor[ROOT, :, None], marker="o", markersize=2.0, color=color, alpha=alpha)


def _draw_pose(ax: Axes3D, view: WindowView, protocol: Protocol, frames: list[int]) -> None:
    """The last observed skeleton and, at each chosen horizon, the true and forecast skeletons (actor frame)."""
    T_actor_map = invert(view.T_map_actor)

    def actor(joints_map: NDArrayFloat) -> NDArrayF64:
        return transform_points(T_actor_map, joints_map.astype(np.float64))

    shown = [actor(view.history_map[-1])]
    _bones(ax, shown[0], HISTORY)
    for k in frames:
        truth = actor(view.truth_map[k])
        _bones(ax, truth, TRUTH)
        shown.append(truth)
        for m, f in enumerate(view.forecasts):
            pred = actor(f.joints_map[k])
            _bones(ax, pred, method_color(m), alpha=0.9)
            shown.append(pred)
        top = np.nanmax(truth[:, 2]) if np.isfinite(truth[:, 2]).any() else truth[ROOT, 2]
        ax.text(truth[ROOT, 0], truth[ROOT, 1], top + 0.15, f"{(k + 1) / protocol.rate_hz:g} s", ha="center",
                fontsize=6)  # fmt: skip
    pts = np.concatenate(shown)
    pts = pts[np.isfinite(pts).all(-1)]
    # equal metres on every axis, each at least 1.5 m long, so a lone skeleton is not stretched
    mid, half = (pts.min(0) + pts.max(0)) / 2.0, np.maximum((pts.max(0) - pts.min(0)) / 2.0, 0.75)
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
    ax.set_zlim(mid[2] - half[2], mid[2] + half[2])
    ax.set_box_aspect(tuple(half))
    ax.view_init(elev=18.0, azim=-70.0)
    ax.set_xlabel("actor x (m)", labelpad=-8)
    ax.set_ylabel("y (m)", labelpad=-8)
    ax.tick_params(pad=-3, labelsize=5)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(3))


def _legend(fig: Figure, view: WindowView) -> None:
    handles: list[Artist] = [Line2D([], [], color=HISTORY, marker="o", markersize=2, label="history"),
               Line2D([], [], color=TRUTH, marker="o", markersize=2, label="ground truth")]  # fmt: skip
    handles += [Line2D([], [], color=method_color(k), marker=MARKERS[k % len(MARKERS)], markersize=2, label=f.label)
                for k, f in enumerate(view.forecasts)]  # fmt: skip
    if view.T_map_base is not None:
        handles.append(Line2D([], [], color=ROBOT, linestyle="none", marker=(3, 0, -90), label="robot"))
        if view.camera is not None:
            handles.append(Patch(facecolor=(*CAMERA, 0.18), edgecolor=CAMERA, linewidth=0.5, label="rear camera"))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4))


def window_figure(
    views: tuple[WindowView, ...],
    protocol: Protocol,
    *,
    extent_m: float | None = None,
    pose_s: tuple[float, ...] = (),
    width: Width | None = None,
) -> Figure:
    """The figure of one or more windows: a map panel each, and a 3D skeleton panel beside it with `pose_s`.

    Args:
        views: the windows (`load_windows`).
        protocol: their protocol (local map spec, rate).
        extent_m: half-width of a crop of the global map around the present root (`map` frame); None draws the
            protocol's local map in the actor frame.
        pose_s: horizons (seconds ahead) whose skeletons the 3D panels show; empty for no 3D panel.
        width: the paper width; default one column for a single map panel, else two.
    """
    per_window = 2 if pose_s else 1
    width = width or (Width.ONE if len(views) * per_window == 1 else Width.TWO)
    cols = max(1, min(len(views), (1 if width is Width.ONE else 2) if pose_s else (2 if width is Width.ONE else 3)))
    rows = -(-len(views) // cols)
    panel_in = width.inches / (cols * per_window)
    frames = _horizon_frames(protocol, pose_s)
    with figure_style():
        fig = new_figure(width, rows * (panel_in + 0.25) + _LEGEND_IN)
        for n, view in enumerate(views):
            r, c = divmod(n, cols)
            ax = fig.add_subplot(rows, cols * per_window, r * cols * per_window + c * per_window + 1)
            T_draw_map = _draw_map(ax, view, protocol.local_map, extent_m)
            _draw_robot(ax, view, T_draw_map)
            _draw_paths(ax, view, T_draw_map)
            ax.set_aspect("equal")
            # a local map the protocol would build from a cloud, drawn from the occupancy map: say so
            from_grid = extent_m is None and view.local_map_from is not protocol.local_map.source
            ax.set_title(
                view.title + ("\nlocal map from the occupancy map (no cloud)" if from_grid else ""), fontsize=6.5
            )
            if pose_s:
                ax3 = cast(Axes3D, fig.add_subplot(rows, cols * per_window, r * cols * per_window + c * per_window + 2,
                                                   projection="3d"))  # fmt: skip
                _draw_pose(ax3, view, protocol, frames)
        _legend(fig, views[0])
    return fig
