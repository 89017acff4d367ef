"""`realim plot dataset`: an overview of a dataset for a paper's data section.

Top: per building, its occupancy map with every walked path over it, coloured by walking speed (one panel per
distinct map: sequences of one building on different floors get a panel each). Bottom: histograms of walking
speed, turn rate and track length over the whole dataset. Everything is read from the root (hip centre) track
resampled onto the protocol's grid (5 Hz under realim-v1) with the protocol's gap rule, so path-only and imported
data sets (any source rate) are summarised alike; a track is a run of valid grid frames.
"""

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from realim.benchmark.protocol import Protocol
from realim.benchmark.windows import load_resampled
from realim.figures.style import HISTORY, FigureError, Width, figure_style, new_figure
from realim.format.dataset import DatasetReader
from realim.format.maps import OccupancyGrid
from realim.format.sequence import MAP_PGM, MAP_YAML
from realim.format.skeleton import ROOT
from realim.geometry import wrap_angle
from realim.palette import occupancy_shades
from realim.typing import NDArrayF64

__all__ = ["MIN_TURN_SPEED_M_S", "SPEED_MAX_M_S", "MapPanel", "Motion", "dataset_figure", "load_overview"]

MIN_TURN_SPEED_M_S: Final = 0.3  # below this the walking direction, hence the turn rate, is noise
SPEED_MAX_M_S: Final = 2.5  # top of the speed colour scale and histogram
_MAP_COLS: Final = 3


@dataclass(frozen=True)
class Motion:
    """The motion statistics of a set of tracks.

    Attributes:
        speed_m_s: (S,) planar root speed of every grid step inside a track, m/s.
        turn_deg_s: (T,) signed change of walking direction per second between consecutive steps (left
            positive), where both steps are faster than MIN_TURN_SPEED_M_S, deg/s.
        track_m: (K,) planar path length of each track (run of valid grid frames), metres.
    """

    speed_m_s: NDArrayF64
    turn_deg_s: NDArrayF64
    track_m: NDArrayF64


@dataclass(frozen=True)
class MapPanel:
    """One map and the tracks walked on it.

    Attributes:
        title: the building (and floor count where a building has several maps).
        grid: the occupancy map.
        tracks_xy: each track's (N, 2) root positions in `map`, metres, on the protocol grid.
        speeds_m_s: each track's (N - 1,) speed of every step, m/s.
        sequences: ids of the sequences drawn.
    """

    title: str
    grid: OccupancyGrid
    tracks_xy: tuple[NDArrayF64, ...]
    speeds_m_s: tuple[NDArrayF64, ...]
    sequences: tuple[str, ...]


def _runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True values of at least two frames."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], valid.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= 2]


def _turns_deg_s(step_xy: NDArrayF64, rate_hz: float) -> NDArrayF64:
    """Signed walking-direction change per second between consecutive steps (both fast enough), deg/s."""
    speed = np.linalg.norm(step_xy, axis=1) * rate_hz
    heading = np.arctan2(step_xy[:, 1], step_xy[:, 0])
    fast = (speed[1:] > MIN_TURN_SPEED_M_S) & (speed[:-1] > MIN_TURN_SPEED_M_S)
    return np.asarray(np.degrees(wrap_angle(np.diff(heading))[fast]) * rate_hz, dtype=np.float64)


def load_overview(dataset: DatasetReader, protocol: Protocol) -> tuple[tuple[MapPanel, ...], Motion]:
    """Every sequence's tracks on the protocol grid, grouped by map, and the dataset's motion statistics.

    Raises:
        FigureError: the dataset has no track of two valid frames.
        FormatError: a sequence cannot be read.
    """
    groups: dict[tuple[str, str], list[tuple[str, list[NDArrayF64], list[NDArrayF64]]]] = {}
    grids: dict[tuple[str, str], OccupancyGrid] = {}
    speeds, turns, lengths = [], [], []
    for reader in dataset.sequences():
        track = load_resampled(reader, protocol)
        files = reader.manifest.get("files", {})
        key = (reader.meta.building, "|".join(files.get(f, {}).get("sha256", reader.id) for f in (MAP_YAML, MAP_PGM)))
        tracks, track_speeds = [], []
        for a, b in _runs(track.valid):
            xy = track.joints_map[a:b, ROOT, :2].astype(np.float64)
            step = np.diff(xy, axis=0)
            speed = np.linalg.norm(step, axis=1) * protocol.rate_hz
            tracks.append(xy)
            track_speeds.append(speed)
            speeds.append(speed)
            turns.append(_turns_deg_s(step, protocol.rate_hz))
            lengths.append(float(np.linalg.norm(step, axis=1).sum()))
        if key not in grids:
            grids[key] = reader.grid
        groups.setdefault(key, []).append((reader.id, tracks, track_speeds))
    if not lengths:
        msg = f"{dataset.path}: no sequence has two valid frames on the {protocol.rate_hz:g} Hz grid; nothing to plot"
        raise FigureError(msg)
    per_building: dict[str, int] = {}
    for building, _ in groups:
        per_building[building] = per_building.get(building, 0) + 1
    panels, seen = [], dict.fromkeys(per_building, 0)
    for key, members in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[1][0][0])):
        building = key[0]
        seen[building] += 1
        title = building if per_building[building] == 1 else f"{building} (map {seen[building]})"
        panels.append(MapPanel(title=title, grid=grids[key], tracks_xy=tuple(t for _, ts, _ in members for t in ts),
                               speeds_m_s=tuple(s for _, _, ss in members for s in ss),
                               sequences=tuple(m[0] for m in members)))  # fmt: skip
    motion = Motion(speed_m_s=np.concatenate(speeds), turn_deg_s=np.concatenate(turns),
                    track_m=np.array(lengths, dtype=np.float64))  # fmt: skip
    return tuple(panels), motion


def _used_extent(panel: MapPanel, margin_m: float = 1.0) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) of the map's known cells and the tracks, with a margin, clipped to the map."""
    grid = panel.grid
    known = np.argwhere(grid.data >= 0)
    pts = [grid.cell_centers(known)] if known.size else []
    pts += list(panel.tracks_xy)
    xy = np.concatenate(pts)
    gx0, gx1, gy0, gy1 = grid.extent_m
    lo, hi = xy.min(0) - margin_m, xy.max(0) + margin_m
    return (max(lo[0], gx0), min(hi[0], gx1), max(lo[1], gy0), min(hi[1], gy1))


def _draw_map(ax: Axes, panel: MapPanel, norm: Normalize) -> LineCollection:
    x0, x1, y0, y1 = _used_extent(panel)
    grid = panel.grid
    ax.imshow(occupancy_shades(grid.data), cmap="gray", vmin=0, vmax=255, origin="lower", extent=grid.extent_m,
              zorder=0, rasterized=True)  # fmt: skip
    segments = np.concatenate([np.stack([xy[:-1], xy[1:]], axis=1) for xy in panel.tracks_xy])
    lines = LineCollection(list(segments), array=np.concatenate(panel.speeds_m_s), cmap="viridis", norm=norm,
                           linewidths=0.9, zorder=2, rasterized=True)  # fmt: skip
    ax.add_collection(lines)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_title(f"{panel.title} · {len(panel.sequences)} sequence{'s' * (len(panel.sequences) != 1)}")
    ax.set_xlabel("map x (m)", fontsize=6)
    ax.set_ylabel("map y (m)", fontsize=6)
    ax.tick_params(labelsize=5.5)
    return lines


def _histogram(ax: Axes, values: NDArrayF64, bins: NDArrayF64, xlabel: str, ylabel: str) -> None:
    ax.hist(np.clip(values, bins[0], bins[-1]), bins=bins.tolist(), color=HISTORY, edgecolor="white", linewidth=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y")


def dataset_figure(panels: tuple[MapPanel, ...], motion: Motion, protocol: Protocol, *,
                   width: Width = Width.TWO) -> Figure:  # fmt: skip
    """The map panels (three to a row) over a row of the three histograms."""
    cols = min(len(panels), _MAP_COLS if width is Width.TWO else 2)
    rows = -(-len(panels) // cols)
    panel_in = width.inches / cols * 0.72
    norm = Normalize(0.0, SPEED_MAX_M_S)
    step_s = 1.0 / protocol.rate_hz
    with figure_style():
        fig = new_figure(width, rows * panel_in + 1.45)
        parts: Any = fig.subfigures(2, 1, height_ratios=[rows * panel_in, 1.45])
        top, bottom = parts
        axes = top.subplots(rows, cols, squeeze=False)
        lines = None
        for ax, panel in zip(axes.flat, panels, strict=False):
            lines = _draw_map(ax, panel, norm)
        for ax in list(axes.flat)[len(panels) :]:
            ax.set_axis_off()
        if lines is not None:
            top.colorbar(lines, ax=axes, label="walking speed (m/s)", shrink=0.8, aspect=30)
        h = bottom.subplots(1, 3)
        _histogram(h[0], motion.speed_m_s, np.linspace(0.0, SPEED_MAX_M_S, 26), "speed (m/s)",
                   f"steps of {step_s:g} s")  # fmt: skip
        turn_max = 180.0
        _histogram(h[1], motion.turn_deg_s, np.linspace(-turn_max, turn_max, 37), "turn rate (deg/s, left +)",
                   f"steps of {step_s:g} s")  # fmt: skip
        h[1].set_yscale("log")
        top_m = max(10.0, float(np.ceil(motion.track_m.max() / 10.0) * 10.0))
        _histogram(h[2], motion.track_m, np.linspace(0.0, top_m, 21), "track length (m)", "tracks")
    return fig
